"""Plain numpy references of the laws, the fuzzy basis and the plants (test code only).

These are the pre-numba implementations, simplified for clarity: slow, written to be read
next to /work/shared/paper/EQUATIONS.md, and never imported by the library. The tests
compare the compiled library against them (and check them against hand-computed values and
finite differences, so the reference itself is not taken on trust).

Modules: :mod:`.jet` (truncated Taylor polynomials), :mod:`.fuzzy` (the rule-grid basis),
:mod:`.afbc` (Ho, Wong & Rad's law), :mod:`.iafc` (Wang's indirect adaptive fuzzy control),
:mod:`.plants` (the Section 6 plants on jets) and :mod:`.ideal` (exact-model backstepping).
"""
