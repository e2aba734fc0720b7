"""What a run leaves behind: run folders, data files, figures, videos, the viewer, the report."""
