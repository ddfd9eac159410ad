"""CfMpfc on the generated C solver (backend "c"): the same iterates as the Python driver
(1e-8 relative) on recorded ticks, bad input reported as Python reports it, a library for
another problem refused, an infeasible QP a status with its reason."""
import dataclasses

import numpy as np
import pytest

from cfmpfc.control.cfmpfc import CfMpfc, CfmpfcSettings
from cfmpfc.control.cfmpfc_c import (DEFAULT_PACKAGE, CSolver, library_path, package_sources, read_ticks,
                                     terrain_query)
from cfmpfc.models.cassie import load_cassie
from cfmpfc.sqp.codegen import CodegenSettings, build_c_library
from cfmpfc.terrain import ConvexFoothold, FootholdSet
from cfmpfc.terrain import terrain as T
from cfmpfc.terrain.terrain import Box, Terrain
from cfmpfc.transcription.cascaded import CascadedNlp, CascadedSettings
from cfmpfc.transcription.reference import TerrainDistance

RTOL = 1e-8


@pytest.fixture(scope="module")
def cassie():
    return load_cassie()


@pytest.fixture(scope="module")
def settings():
    """The default problem with CasADi's VM (nothing to compile on the Python side)."""
    base = CascadedSettings()
    vm = dataclasses.replace(base.whole_body, codegen=CodegenSettings(backend="casadi"))
    return dataclasses.replace(base, whole_body=vm)


@pytest.fixture(scope="module")
def library():
    """The committed package's solver, compiled once through the code cache."""
    if not (DEFAULT_PACKAGE / "cfm_api.c").is_file():
        pytest.fail("codegen/cfmpfc/ has no solver: run `cfmpfc codegen cfmpfc --solver`")
    try:
        return str(library_path(None))
    except RuntimeError as exc:
        pytest.skip(f"C solver not buildable here: {exc}")


@pytest.fixture(scope="module")
def pair(cassie, settings, library):
    """Two planners on the same problem: the Python driver and the C backend."""
    nlp = CascadedNlp(cassie, T.flat(), settings)
    nlp_c = CascadedNlp(cassie, T.flat(), settings, nlp.wb.fn, nlp.fn)
    return nlp, nlp_c


def relative(a, b) -> float:
    return float(np.abs(a - b).max() / max(1.0, np.abs(a).max()))


def replay(py, cc, states, footholds):
    """Both planners over the same ticks; per tick (Python tick, C tick, relative z error)."""
    out = []
    for t, q, v in states:
        a, b = py.step(t, q, v, footholds), cc.step(t, q, v, footholds)
        err = relative(a.sqp.z, b.sqp.z) if a.sqp is not None and a.sqp.z is not None else np.nan
        out.append((a, b, err))
    return out


def check_same(rows):
    for k, (a, b, err) in enumerate(rows):
        assert b.status == a.status, (k, a.message, b.message)
        assert b.sqp.status == a.sqp.status and b.sqp.iterations == a.sqp.iterations, k
        assert err <= RTOL, (k, err)
        assert b.plan.regions == a.plan.regions and b.footsteps_inside == a.footsteps_inside, k
        assert b.admm.polished == a.admm.polished and b.admm.qp_iterations == a.admm.qp_iterations, k
        assert np.allclose(b.plan.trajectory.times, a.plan.trajectory.times, rtol=0, atol=1e-14)
        assert np.array_equal(b.plan.trajectory.contact, a.plan.trajectory.contact)
        assert abs(b.admm.correction - a.admm.correction) <= 1e-8, k
        assert set(b.timings) >= {"setup", "solve", "projection", "line_search", "total"}


def test_c_iterates_equal_python_on_the_recorded_ticks(cassie, pair, library):
    """The package's recorded tick sequence (stepping stones: box footholds)."""
    boxes, footholds, velocity, states = read_ticks(DEFAULT_PACKAGE / "ticks.txt")
    nlp, nlp_c = pair
    for n in (nlp, nlp_c):
        n.wb.terrain = terrain_query(boxes)
    py = CfMpfc(nlp)
    cc = CfMpfc(nlp_c, CfmpfcSettings(backend="c", c_library=library))
    fs = FootholdSet(footholds)
    rows = replay(py, cc, states, fs)
    check_same(rows)
    assert len({r for a, _, _ in rows for r in a.plan.regions}) >= 2     # it steps onto stones
    assert any(a.admm.correction > 0 for a, _, _ in rows)
    # the C planner's candidates are the Python planner's
    assert [id(f) for f in cc.footholds] == [id(f) for f in py.footholds]
    # solve to tolerance from the last state: the same iterates too
    t, q, v = states[-1]
    a, b = py.step(t + 0.05, q, v, fs, iterations=15), cc.step(t + 0.05, q, v, fs, iterations=15)
    assert b.sqp.iterations == a.sqp.iterations > 1 and relative(a.sqp.z, b.sqp.z) <= RTOL


@pytest.mark.slow
def test_c_iterates_equal_python_with_the_between_knot_clearance(cassie, settings, tmp_path_factory):
    """A package generated with `codegen cfmpfc --solver --swing-midpoint 4000` (the rows
    on, as `sim cfmpfc --swing-midpoint 4000` plans): the same iterates on its recorded
    ticks, on which the rows are active."""
    from cfmpfc.commands.codegen.cfmpfc import export
    from cfmpfc.transcription.cascaded import with_swing_midpoint
    out = tmp_path_factory.mktemp("package_midpoint")
    export(out, solver=True, swing_midpoint=4000.0)
    built = build_c_library(package_sources(out), "cfmpfc_solver_midpoint",   # -O0: a quick build
                            CodegenSettings(flags=("-O0", "-fPIC", "-shared")))
    if built.library is None:
        pytest.skip(f"C solver not buildable here: {built.record.message}")
    lib = str(built.record.library)
    s = with_swing_midpoint(settings, 4000.0)
    boxes, footholds, velocity, states = read_ticks(out / "ticks.txt")
    nlp = CascadedNlp(cassie, T.flat(), s)
    nlp_c = CascadedNlp(cassie, T.flat(), s, nlp.wb.fn, nlp.fn)
    for n in (nlp, nlp_c):
        n.wb.terrain = terrain_query(boxes)
    py = CfMpfc(nlp)
    cc = CfMpfc(nlp_c, CfmpfcSettings(backend="c", c_library=lib))
    fs = FootholdSet(footholds)
    rows, active = [], 0
    for t, q, v in states:
        rows += replay(py, cc, [(t, q, v)], fs)
        active += int(np.count_nonzero(py.solver.values.r[nlp.wb.r_swing_mid[0]]))
    check_same(rows)
    assert active > 0
    with pytest.raises(ValueError, match="regenerate"):        # the committed package: weight 0
        CfMpfc(CascadedNlp(cassie, T.flat(), s, nlp.wb.fn, nlp.fn),
               CfmpfcSettings(backend="c", c_library=str(library_path(None))))


def test_c_iterates_equal_python_on_yawed_stones(cassie, settings, library):
    """General footholds (yawed: halfspace rows, DAQP / exact projection in the correction)."""
    from cfmpfc.control.cfmpfc import plan_state_at
    rng = np.random.default_rng(3)
    base = T.stepping_stones(np.random.default_rng(2), d_min=0.45)
    boxes = [base.boxes[0]] + [Box(b.center, b.size, rng.uniform(-0.25, 0.25)) for b in base.boxes[1:-1]] \
        + [base.boxes[-1]]
    terrain = Terrain("yawed", tuple(boxes), base.goal_x, base.start, base.margin)
    nlp = CascadedNlp(cassie, terrain, settings)
    nlp_c = CascadedNlp(cassie, terrain, settings, nlp.wb.fn, nlp.fn)
    py, cc = CfMpfc(nlp), CfMpfc(nlp_c, CfmpfcSettings(backend="c", c_library=library))
    q = cassie.nominal_configuration(stance_width=0.2, pelvis_height=0.95)
    q[0] -= 0.3
    v, t, rows = np.zeros(cassie.nv), 0.0, []
    for _ in range(18):
        rows += replay(py, cc, [(t, q, v)], terrain.footholds)
        t += 0.05
        q, v = plan_state_at(py.plan, cassie.model, t)
    check_same(rows)
    general = {i for a, _, _ in rows for i in a.plan.regions if py.footholds[i].normal[2] == 1.0
               and np.count_nonzero(np.abs(py.footholds[i].A) > 1e-12) > 4}
    assert general, "no yawed foothold was chosen"


def nan_foothold():
    f = ConvexFoothold.rectangle([0.3, 0.0, 0.0], 0.4, 0.4)
    A = f.A.copy()
    A[0, 0] = np.nan
    object.__setattr__(f, "A", A)
    return f


def test_bad_input_is_reported_as_python_reports_it(cassie, settings, library):
    """The cases of test_cfmpfc.test_bad_input_is_reported_and_the_plan_kept, C beside Python."""
    nlp = CascadedNlp(cassie, T.flat(), settings)
    nlp_c = CascadedNlp(cassie, T.flat(), settings, nlp.wb.fn, nlp.fn)
    py, cc = CfMpfc(nlp), CfMpfc(nlp_c, CfmpfcSettings(backend="c", c_library=library))
    q = cassie.nominal_configuration(stance_width=0.2, pelvis_height=0.95)
    v = np.zeros(cassie.nv)
    flat = T.flat().footholds
    bad_q = q.copy()
    bad_q[5] = np.nan
    unnormed = q.copy()
    unnormed[3:7] *= 1.1
    bent = q.copy()
    bent[7] = cassie.q_upper[0] + 0.5
    far = FootholdSet([ConvexFoothold.rectangle([30.0, 0.0, 0.0], 0.5, 0.5)])
    mixed = FootholdSet(list(flat) + [ConvexFoothold.rectangle([0.3, 0.0, 0.0], 0.4, 0.4)])
    mixed.footholds.append(nan_foothold())
    cases = [(0.0, bad_q, v, flat, "invalid_state"), (0.0, q[:-1], v, flat, "invalid_state"),
             (0.0, unnormed, v, flat, "invalid_state"), (0.0, bent, v, flat, "invalid_state"),
             (-1.0, q, v, flat, "invalid_state"), (0.0, q, v, flat, "ok"),
             (0.05, q, v, far, "no_foothold"), (0.05, q, v, FootholdSet([]), "invalid_footholds"),
             (0.05, q, v, [nan_foothold()], "invalid_footholds"), (0.05, q, v, None, "invalid_footholds"),
             (0.05, q, v, mixed, "ok"), (0.1, q, v, flat, "ok")]
    for t, qq, vv, fs, status in cases:
        a, b = py.step(t, qq, vv, fs), cc.step(t, qq, vv, fs)
        assert a.status == status, a.message
        assert b.status == a.status and b.message == a.message, (b.message, a.message)
        assert b.used_previous_plan == a.used_previous_plan
        assert b.footholds_dropped == a.footholds_dropped
        if status == "ok":
            assert relative(a.sqp.z, b.sqp.z) <= RTOL
        else:
            assert b.plan is cc.plan
    assert cc.plan is not None and "dropped 1" in cc.step(0.15, q, v, mixed).message
    py.step(0.15, q, v, mixed)
    py.reset()
    cc.reset()
    a, b = py.step(0.2, q, v, flat), cc.step(0.2, q, v, flat)                 # cold again
    assert b.sqp.iterations == a.sqp.iterations > 1 and relative(a.sqp.z, b.sqp.z) <= RTOL


def test_infeasible_qp_is_a_status_with_its_reason(cassie, settings, library):
    nlp = CascadedNlp(cassie, T.flat(), settings)
    cc = CfMpfc(nlp, CfmpfcSettings(backend="c", c_library=library))
    q = cassie.nominal_configuration(stance_width=0.2, pelvis_height=0.95)
    v = np.zeros(cassie.nv)
    first = cc.step(0.0, q, v, T.flat().footholds)
    assert first.status == "ok"
    row = nlp.c_stitch[0].start                       # an equality row: 1 <= c <= 0
    cc._c.solver.override_bounds(row, 1.0, 0.0)
    tick = cc.step(0.05, q, v, T.flat().footholds)
    assert tick.status == "solver_failed" and tick.used_previous_plan and tick.plan is first.plan
    assert tick.sqp.status.value == "qp_failed" and tick.sqp.qp_status.value == "infeasible"
    assert f"crossed bounds on row {row}" in tick.message
    cc._c.solver.override_bounds(-1, 0.0, 0.0)
    assert cc.step(0.1, q, v, T.flat().footholds).status == "ok"


def test_library_for_another_problem_or_version_is_refused(cassie, settings, library):
    other = dataclasses.replace(settings, slots=6)
    nlp = CascadedNlp(cassie, T.flat(), other)
    with pytest.raises(ValueError, match="generated for problem"):
        CfMpfc(nlp, CfmpfcSettings(backend="c", c_library=library))
    with pytest.raises(ValueError, match="generated for problem"):
        CSolver(library, "0" * 24)
    s = CSolver(library)                                    # no expectation: its own layout
    import ctypes
    err, msg = ctypes.c_int(0), ctypes.create_string_buffer(256)
    assert not s.lib.cfm_create(s.version + 1, None, None, ctypes.byref(err), msg, 256)
    assert err.value == 1 and b"API version" in msg.value
    s.close()
    from cfmpfc.transcription.cascaded import with_cost_weights
    shank = CascadedNlp(cassie, T.flat(), with_cost_weights(settings, swing_shank=100.0))
    with pytest.raises(ValueError, match="swing_shank"):     # rows the C solver does not have
        CfMpfc(shank, CfmpfcSettings(backend="c", c_library=library))
    with pytest.raises(ValueError, match="c_library"):
        CfmpfcSettings(backend="c", c_library=3)
    with pytest.raises(ValueError, match="no C solver package"):
        CfMpfc(CascadedNlp(cassie, T.flat(), settings), CfmpfcSettings(backend="c", c_library=str(
            DEFAULT_PACKAGE.parent)))


def test_wrong_sizes_and_non_finite_inputs_raise_naming_the_field(library):
    s = CSolver(library)
    with pytest.raises(ValueError, match="state: expected q"):
        s.set_state(0.0, np.zeros(s.nq + 1), np.zeros(s.nv))
    with pytest.raises(ValueError, match="terrain.half"):
        s.set_terrain(np.zeros((2, 3)), np.ones((1, 3)), np.ones(2), np.zeros(2))
    with pytest.raises(ValueError, match="non-finite box"):
        s.set_terrain(np.full((1, 3), np.nan), np.ones((1, 3)), np.ones(1), np.zeros(1))
    with pytest.raises(ValueError, match="command"):
        s.set_command((np.nan, 0.0))
    with pytest.raises(ValueError, match="footholds: 200"):
        s.set_footholds([ConvexFoothold.rectangle([0, 0, 0], 1, 1)] * 200)    # capacity 128
    with pytest.raises(RuntimeError, match="no state"):
        s.rti_step()
    assert s.plan_arrays() is None and s.iterate() is None
    # a second live solver of the same library gets a private copy of the workspace
    s2 = CSolver(library)
    assert s2._copy is not None and s2.handle
    s2.close()
    s.close()


def test_two_c_planners_alive_give_the_same_plans(cassie, settings, library):
    nlp = CascadedNlp(cassie, T.flat(), settings)
    a = CfMpfc(nlp, CfmpfcSettings(backend="c", c_library=library))
    b = CfMpfc(CascadedNlp(cassie, T.flat(), settings, nlp.wb.fn, nlp.fn),
               CfmpfcSettings(backend="c", c_library=library))
    q = cassie.nominal_configuration(stance_width=0.2, pelvis_height=0.95)
    v = np.zeros(cassie.nv)
    for t in (0.0, 0.05):
        ta, tb = a.step(t, q, v, T.flat().footholds), b.step(t, q, v, T.flat().footholds)
        assert ta.status == tb.status == "ok" and np.array_equal(ta.sqp.z, tb.sqp.z)
    assert isinstance(nlp.wb.terrain, TerrainDistance)


def test_walking_velocity_is_a_per_tick_command(cassie, settings, library):
    """A planner built for another velocity runs the same library; changing the velocity
    between ticks (as the walker does) changes the C plan exactly as the Python one."""
    def with_velocity(s, vel):
        return dataclasses.replace(s, whole_body=dataclasses.replace(s.whole_body, velocity=vel))

    slow = with_velocity(settings, (0.3, 0.1))
    nlp = CascadedNlp(cassie, T.flat(), slow)
    nlp_c = CascadedNlp(cassie, T.flat(), slow, nlp.wb.fn, nlp.fn)
    py, cc = CfMpfc(nlp), CfMpfc(nlp_c, CfmpfcSettings(backend="c", c_library=library))
    q = cassie.nominal_configuration(stance_width=0.2, pelvis_height=0.95)
    v = np.zeros(cassie.nv)
    for k, t in enumerate((0.0, 0.05, 0.1, 0.15)):
        if k == 2:
            for n in (nlp, nlp_c):
                n.settings = with_velocity(n.settings, (0.6, -0.05))
                n.wb.settings = n.settings.whole_body
        (a, b, err), = replay(py, cc, [(t, q, v)], T.flat().footholds)
        assert a.status == b.status == "ok" and err <= RTOL, (t, err)
