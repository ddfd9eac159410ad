"""CF-MPFC controller: bad input keeps a valid plan; open-loop RTI rollouts over stones and blocks."""
import dataclasses

import numpy as np
import pytest

from cfmpfc.control.cfmpfc import CfMpfc, CfmpfcSettings, plan_state_at
from cfmpfc.models.cassie import load_cassie
from cfmpfc.sqp.codegen import CodegenSettings
from cfmpfc.terrain import ConvexFoothold, FootholdSet
from cfmpfc.terrain import terrain as T
from cfmpfc.transcription.cascaded import CascadedNlp, CascadedSettings
from cfmpfc.transcription.reference import TerrainDistance


def cascaded_settings(tmp_path_factory):
    cache = tmp_path_factory.getbasetemp() / "cfmpfc_codegen_cache"
    base = CascadedSettings()
    cg = CodegenSettings(cache_dir=str(cache), flags=("-O1", "-fPIC", "-shared"))
    return dataclasses.replace(base, whole_body=dataclasses.replace(base.whole_body, codegen=cg))


@pytest.fixture(scope="module")
def cassie():
    return load_cassie()


@pytest.fixture(scope="module")
def settings(tmp_path_factory):
    return cascaded_settings(tmp_path_factory)


@pytest.fixture(scope="module")
def flat_nlp(cassie, settings):
    return CascadedNlp(cassie, T.flat(), settings)


def standing(cassie, x=0.0):
    q = cassie.nominal_configuration(stance_width=0.2, pelvis_height=0.95)
    q[0] += x
    return q, np.zeros(cassie.nv)


def nan_foothold():
    f = ConvexFoothold.rectangle([0.3, 0.0, 0.0], 0.4, 0.4)
    A = f.A.copy()
    A[0, 0] = np.nan
    object.__setattr__(f, "A", A)          # corrupted after validation (e.g. a perception bug)
    return f


def test_bad_input_is_reported_and_the_plan_kept(cassie, flat_nlp):
    ctl = CfMpfc(flat_nlp)
    q, v = standing(cassie)
    footholds = T.flat().footholds
    # a bad state before any plan: reported, nothing to keep
    bad = q.copy()
    bad[5] = np.nan
    tick = ctl.step(0.0, bad, v, footholds)
    assert tick.status == "invalid_state" and tick.plan is None
    tick = ctl.step(0.0, q, v, footholds)
    assert tick.status == "ok", tick.message
    plan = tick.plan
    q1, v1 = plan_state_at(plan, cassie.model, 0.05)
    # no foothold near the robot
    far = FootholdSet([ConvexFoothold.rectangle([30.0, 0.0, 0.0], 0.5, 0.5)])
    tick = ctl.step(0.05, q1, v1, far)
    assert tick.status == "no_foothold" and tick.used_previous_plan and tick.plan is plan
    # an empty set, a set of NaN footholds, something that is not a set at all
    for bad_set, status in ((FootholdSet([]), "invalid_footholds"),
                            ([nan_foothold()], "invalid_footholds"), (None, "invalid_footholds")):
        tick = ctl.step(0.05, q1, v1, bad_set)
        assert tick.status == status and tick.plan is plan, tick.message
    # a NaN foothold among good ones is dropped and said so; the tick goes on
    mixed = FootholdSet(list(footholds) + [ConvexFoothold.rectangle([0.3, 0.0, 0.0], 0.4, 0.4)])
    mixed.footholds.append(nan_foothold())
    tick = ctl.step(0.05, q1, v1, mixed)
    assert tick.status == "ok" and tick.footholds_dropped == 1 and "dropped 1" in tick.message
    assert tick.footsteps_inside
    # the foothold set changes size between ticks: same structure, valid plans
    n_con = ctl.solver.structure.n_con
    q2, v2 = plan_state_at(tick.plan, cassie.model, 0.10)
    tick = ctl.step(0.10, q2, v2, footholds)
    assert tick.status == "ok" and tick.footholds_used == len(footholds)
    assert ctl.solver.structure.n_con == n_con
    assert tick.footsteps_inside
    # a foothold that passed last tick is corrupted in place: caught again, not cached
    extra = ConvexFoothold.rectangle([0.3, 0.0, 0.0], 0.4, 0.4)
    fs = FootholdSet(list(footholds) + [extra])
    q3, v3 = plan_state_at(tick.plan, cassie.model, 0.15)
    tick3 = ctl.step(0.15, q3, v3, fs)
    assert tick3.status == "ok" and tick3.footholds_dropped == 0
    A = extra.A.copy()
    A[0, 0] = np.nan
    object.__setattr__(extra, "A", A)
    tick4 = ctl.step(0.15, q3, v3, fs)
    assert tick4.status == "ok" and tick4.footholds_dropped == 1
    # bad walking time
    tick2 = ctl.step(-1.0, q2, v2, footholds)
    assert tick2.status == "invalid_state" and tick2.plan is tick4.plan


def test_settings_validate_and_name_the_field():
    for kw, name in (({"iterations": 0}, "iterations"), ({"foothold_radius": -1.0}, "foothold_radius")):
        with pytest.raises(ValueError, match=name):
            CfmpfcSettings(**kw)
    with pytest.raises(ValueError, match="slots"):
        CascadedSettings(slots=1)


def rollout(cassie, terrain, settings, x0, seconds, dt=0.05):
    """Open loop: each tick starts from the previous plan's state dt later."""
    ctl = CfMpfc(CascadedNlp(cassie, terrain, settings))
    q, v = standing(cassie, x0)
    ticks, t = [], 0.0
    for _ in range(int(round(seconds / dt))):
        tick = ctl.step(t, q, v, terrain.footholds)
        assert tick.status == "ok", f"t={t:.2f}: {tick.message}"
        ticks.append(tick)
        t += dt
        q, v = plan_state_at(ctl.plan, cassie.model, t)
    return ctl, ticks


def landings(ticks):
    """(stance-foot point, step number) each time a new stance starts."""
    out, last = [], None
    for tick in ticks:
        if tick.plan.step != last:
            out.append(tick.plan.footsteps[0])
            last = tick.plan.step
    return out[1:]


@pytest.mark.slow
def test_rollout_lands_footsteps_inside_stepping_stones(cassie, settings):
    terrain = T.stepping_stones(np.random.default_rng(1), d_min=0.4)
    ctl, ticks = rollout(cassie, terrain, settings, -0.3, 2.4)
    lands = landings(ticks)
    assert len(lands) >= 4
    on_stone = 0
    for p in lands:
        # every landing is on a physical top face (stones or platform) at its height
        i = terrain.surfaces.containing(p, tol=0.02)
        assert i >= 0, p
        on_stone += int(0 < i < len(terrain.surfaces) - 1)
    assert on_stone >= 2
    full = 0
    for tick in ticks:
        assert tick.admm.violation <= 1e-9           # every polished QP step is a member
        if tick.sqp.log[-1].beta == 1.0:             # a full step keeps the plan's footsteps in
            assert tick.footsteps_inside
            full += 1
    assert full >= len(ticks) // 2


@pytest.mark.slow
@pytest.mark.parametrize("height", [0.20, 0.25, 0.30])
def test_rollout_clears_block_edges_and_steps_up_and_down(cassie, settings, height):
    """(The 30 cm block failed here, the plan's hip roll past its limit going down, until
    the swing foot kept its lateral gap from the stance foot: CostWeights.separation.)

    With table D.1's stance width (0.2 m). With the default 0.15 (`cascaded.STANCE_WIDTH`,
    for the beam) the rollout's swing foot dips 0.1 mm (25 cm) and 6.8 mm (30 cm) into the
    block's edge mid-swing (measured at bf83f5c); the closed loop's clearance in MuJoCo is
    measured by `bench walking --controller cfmpfc` (README)."""
    settings = dataclasses.replace(settings, whole_body=dataclasses.replace(
        settings.whole_body, stance_width=0.2))
    terrain = T.blocks(height, block_length=0.6)
    ctl, ticks = rollout(cassie, terrain, settings, 0.1, 6.0)
    dist = TerrainDistance(terrain)
    gait = ctl.nlp.wb.gait
    worst_inner, worst = 1.0, 1.0
    for tick in ticks:
        traj = tick.plan.trajectory          # executed: knot 0 of every tick's plan
        q, t0 = traj.q[0], traj.times[0]
        frac = gait.swing_fraction(np.array([t0]))[0]                   # (left, right)
        for foot in (0, 1):
            if np.isnan(frac[foot]) or frac[foot] == 0.0:
                continue
            phi, _ = dist.distance(cassie.contact_positions(q)[2 * foot:2 * foot + 2])
            worst = min(worst, phi.min())
            if 0.15 < frac[foot] < 0.85:        # away from lift-off and touchdown
                worst_inner = min(worst_inner, phi.min())
    assert worst_inner >= 0.0, worst_inner     # the swing foot clears the edges
    # lift-off / touchdown knots, where the foot touches the ground next to the block: a
    # few mm of contact tolerance (one inexact QP per tick)
    assert worst >= -0.01, worst
    heights = [p[2] for p in landings(ticks)]
    assert max(heights) == pytest.approx(height, abs=0.03)    # up ...
    assert heights[-1] == pytest.approx(0.0, abs=0.03)        # ... and down again
