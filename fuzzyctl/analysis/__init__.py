"""What a trajectory says: the verdict, the metrics, the judged window, the units."""
