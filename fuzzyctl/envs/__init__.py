"""Environments for reinforcement-learning libraries: Gymnasium (:mod:`~fuzzyctl.envs.gym`)."""
