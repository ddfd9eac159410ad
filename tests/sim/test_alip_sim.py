"""Reduced-order closed loop: MPFC walks the thesis's scenes."""
import numpy as np
import pytest

from cfmpfc.control.mpfc import ControllerSettings, MpfcController
from cfmpfc.sim.alip_sim import AlipSimSettings, simulate
from cfmpfc.terrain import ConvexFoothold, FootholdSet, beam, flat, stairs, stepping_stones


def _walk(terrain, t_max=20.0, **kw):
    c = MpfcController(terrain.footholds, ControllerSettings(**kw))
    return simulate(terrain, c, AlipSimSettings(v_des=(0.375, 0.0), t_max=t_max))


def test_footsteps_land_on_surfaces_and_alternate():
    t = stepping_stones(np.random.default_rng(3), d_min=0.5)
    run = _walk(t)
    assert run.success, run.reason
    steps = np.asarray(run.footsteps)
    for p in steps:
        assert any(f.contains(p, tol=1e-6) for f in t.surfaces)
    dy = np.diff(steps[:, 1])
    assert np.all(np.sign(dy[::2]) == np.sign(dy[0])) and np.all(np.sign(dy[1::2]) == -np.sign(dy[0]))


def test_falls_are_reported_not_raised():
    t = stepping_stones(np.random.default_rng(0), d_min=0.5)
    c = MpfcController(FootholdSet([ConvexFoothold.rectangle([-0.3, 0.0, 0.0], 0.3, 2.0)]), ControllerSettings())
    run = simulate(t, c, AlipSimSettings(v_des=(1.5, 0.0), t_max=5.0))  # can only step in place
    assert not run.success and run.reason


@pytest.mark.slow
def test_crosses_random_stones_d50():
    wins = sum(_walk(stepping_stones(np.random.default_rng(seed), d_min=0.5)).success for seed in range(20))
    assert wins >= 18


@pytest.mark.slow
def test_walks_beam_and_stairs():
    assert _walk(beam(), t_max=30.0).success
    assert _walk(stairs(depth=0.27, rise=0.15, up=True)).success
    assert _walk(stairs(depth=0.27, rise=0.15, up=False)).success


def test_disturbances_are_applied_and_flat_ground_still_walks():
    t = flat()
    clean = _walk(t)
    c = MpfcController(t.footholds, ControllerSettings())
    noisy = simulate(t, c, AlipSimSettings(v_des=(0.375, 0.0), footstep_noise=0.01, state_noise=1.0),
                     rng=np.random.default_rng(1))
    assert noisy.success, noisy.reason
    # the touchdowns differ from the undisturbed run (same plan otherwise)
    n = min(len(clean.footsteps), len(noisy.footsteps))
    assert np.abs(np.asarray(clean.footsteps[1:n]) - np.asarray(noisy.footsteps[1:n])).max() > 1e-3
    with pytest.raises(ValueError, match="footstep_noise"):
        AlipSimSettings(footstep_noise=-1.0)
