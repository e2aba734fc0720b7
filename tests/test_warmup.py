"""The warm-up that compiles numba's kernels on all cores before a long job
(fuzzyctl.studies.warmup): what it runs, how it groups, and that a finished warm-up is
remembered."""

from fuzzyctl.studies import warmup
from fuzzyctl.studies.warmup import Unit


def test_units_are_what_each_experiment_can_run():
    found = warmup.units(("ex1_pendulum", "robots/dmc_cartpole"),
                         ("analytic", "compiled", "callback"))
    ex1 = {(u.controller, u.engine) for u in found if u.experiment == "ex1_pendulum"}
    assert ex1 == {(c, e) for c in ("afbc", "iafc", "ideal")
                   for e in ("analytic", "compiled", "callback")}
    robot = {(u.controller, u.engine) for u in found if u.experiment == "robots/dmc_cartpole"}
    # a plant spec: no analytic plant, so no analytic backend and no ideal backstepping
    assert robot == {("afbc", "compiled"), ("afbc", "callback")}


def test_groups_are_one_per_side_each_starting_with_its_costliest_compile():
    todo = [Unit("a", "afbc", "analytic"), Unit("b", "afbc", "analytic"),
            Unit("a", "afbc", "callback"), Unit("a", "ideal", "analytic"),
            Unit("a", "ideal", "compiled"), Unit("a", "afbc", "compiled"),
            Unit("robots/jaco_arm", "afbc", "compiled"), Unit("a", "iafc", "compiled")]
    got = warmup.groups(todo)
    assert sorted(u for g in got for u in g) == sorted(todo)
    analytic, mujoco = got
    assert {u.engine for u in analytic} == {"analytic"}
    assert "analytic" not in {u.engine for u in mujoco}
    assert analytic[0] == Unit("a", "ideal", "analytic")  # the ideal law's entry: longest
    assert (mujoco[0].controller, mujoco[0].engine) == ("afbc", "compiled")
    assert warmup.groups([Unit("a", "afbc", "compiled")]) == [[Unit("a", "afbc", "compiled")]]


def test_units_cover_the_multi_joint_specs_and_the_stage_law():
    found = warmup.units(("robots/jaco_arm",), ("analytic", "compiled"),
                         (("ex1_pendulum", ("simulation.law_at=stages",)),))
    assert found == [Unit("robots/jaco_arm", "afbc", "compiled"),
                     Unit("robots/jaco_arm", warmup.BASELINE, "callback"),
                     Unit("ex1_pendulum", "afbc", "compiled", ("simulation.law_at=stages",))]
    assert warmup.marker_path(found[2]).name == (
        "ex1_pendulum-afbc-compiled-simulation.law_at_stages")
    shipped = {u.experiment for u in warmup.units()}
    assert {"robots/two_link_arm", "robots/dmc_reacher", "robots/jaco_arm"} <= shipped
    assert not any(u.overrides for u in warmup.units())  # reproduce runs no law_at = stages


def test_a_finished_warm_up_is_remembered_and_a_failed_one_is_not(tmp_path, monkeypatch):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    good = [Unit("ex1_pendulum", "afbc", "analytic")]
    done = warmup.warm_cache(good, workers=1)
    assert [u for u, _ in done] == good and isinstance(done[0][1], float)
    assert warmup.marker_path(good[0]).exists()
    assert warmup.warm_cache(good, workers=1) == []  # remembered: nothing run
    assert len(warmup.warm_cache(good, workers=1, force=True)) == 1
    more = good + [Unit("ex1_pendulum", "iafc", "analytic")]
    assert [u for u, _ in warmup.warm_cache(more, workers=1)] == more[1:]  # only the new
    bad = [Unit("ex1_pendulum", "no_such_law", "analytic")]
    (unit, error), = warmup.warm_cache(bad, workers=1)
    assert "no_such_law" in error
    assert not warmup.marker_path(bad[0]).exists()  # tried again next time
