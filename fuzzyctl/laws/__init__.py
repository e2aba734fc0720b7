"""The control laws: the paper's AFBC, Wang's IAFC, exact-model backstepping, and yours
(every law registered by name in :mod:`fuzzyctl.laws.registry`)."""


def __getattr__(name: str):
    if name == "CONTROLLERS":  # the built-in laws' names, from the registry
        from fuzzyctl.laws.registry import builtin_names

        return builtin_names()
    raise AttributeError(f"module 'fuzzyctl.laws' has no attribute {name!r}")
