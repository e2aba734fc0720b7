"""From a file to a run's configuration: TOML, the typed experiment, specs and designs.

* :mod:`~fuzzyctl.config.toml`: TOML files and ``--set`` overrides, read into plain data;
* :mod:`~fuzzyctl.config.experiment`: the typed experiment (:class:`ExperimentConfig`);
* :mod:`~fuzzyctl.config.spec`: ``load_experiment``, ``check_spec``: a file, checked, with
  a robot spec's design derived (:mod:`~fuzzyctl.config.robot_spec`,
  :mod:`~fuzzyctl.config.joint_spec`, :mod:`~fuzzyctl.config.demand`);
* :mod:`~fuzzyctl.config.model_cache`: the compiled model and plant of a config;
* :mod:`~fuzzyctl.config.camera`: the ``[video]`` table.
"""
