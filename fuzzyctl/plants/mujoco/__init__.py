"""MuJoCo models as plants: loading (:mod:`~fuzzyctl.plants.mujoco.models`), variants, the
plant objects (:mod:`~fuzzyctl.plants.mujoco.plant`), the model's bounds and the one place
that sets MuJoCo's control callback (:mod:`~fuzzyctl.plants.mujoco.callback`)."""
