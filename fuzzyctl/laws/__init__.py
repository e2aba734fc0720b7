"""The control laws: the paper's AFBC, Wang's IAFC, exact-model backstepping."""

#: The built-in controllers, by the names experiment files and the CLI use.
CONTROLLERS = ("afbc", "iafc", "ideal")
