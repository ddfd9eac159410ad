"""Cascaded-fidelity transcription: stitching map vs Pinocchio, ALIP tail vs cfmpfc.models.alip,
footstep bookkeeping, Jacobians vs finite differences."""
import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from cfmpfc.models.alip import AlipModel
from cfmpfc.models.cassie import load_cassie
from cfmpfc.sqp.codegen import CodegenSettings
from cfmpfc.sqp.sqp import NlpValues
from cfmpfc.terrain import terrain as T
from cfmpfc.transcription.cascaded import CascadedNlp, CascadedSettings


def cascaded_settings(tmp_path_factory, **kw):
    """Session-wide tmp compile cache, low optimisation."""
    cache = tmp_path_factory.getbasetemp() / "cfmpfc_codegen_cache"
    base = CascadedSettings()
    cg = CodegenSettings(cache_dir=str(cache), flags=("-O1", "-fPIC", "-shared"))
    return dataclasses.replace(base, whole_body=dataclasses.replace(base.whole_body, codegen=cg), **kw)


@pytest.fixture(scope="module")
def cassie():
    return load_cassie()


@pytest.fixture(scope="module")
def nlp(cassie, tmp_path_factory):
    return CascadedNlp(cassie, T.flat(), cascaded_settings(tmp_path_factory))


def standing(cassie, x=0.0):
    q = cassie.nominal_configuration(stance_width=0.2, pelvis_height=0.95)
    q[0] += x
    return q, np.zeros(cassie.nv)


def prepared(nlp, cassie, t, rng=None):
    q, v = standing(cassie)
    if rng is not None:
        v = rng.normal(0, 0.1, cassie.nv)
    z = np.zeros(nlp.n_var)
    wb = nlp.wb
    z[:wb.n_var] = wb.pack(np.tile(q, (wb.K + 1, 1)), np.tile(v, (wb.K + 1, 1)), np.zeros((wb.K, 12)),
                           np.zeros((wb.K, 2)), np.zeros((wb.nt, wb.nu)))
    nlp.update(t, q, v, z)
    g = nlp.reference_guess()
    nlp.update(t, q, v, g)
    return g, q, v


def test_stitching_map_matches_pinocchio_centroidal_momentum(nlp, cassie):
    rng = np.random.default_rng(3)
    model, data = cassie.model, cassie.model.createData()
    g, _, _ = prepared(nlp, cassie, 0.1)
    for _ in range(3):
        z = g.copy()
        K = nlp.K
        Q = z[nlp.wb.zs[0]].reshape(K + 1, nlp.wb.nq)
        V = z[nlp.wb.zs[1]].reshape(K + 1, nlp.wb.nv)
        Q[K] = pin.integrate(model, Q[K], rng.normal(0, 0.1, cassie.nv))
        V[K] = rng.normal(0, 0.5, cassie.nv)
        z[nlp.Pz[nlp.F]] += rng.normal(0, 0.1, 3)
        xc = rng.normal(0, 1, 4)
        z[nlp.XCz] = xc
        out = NlpValues.allocate(nlp.structure)
        nlp.evaluate(z, out, derivatives=False)
        g_nlp = out.c[nlp.c_stitch[0]] + xc
        # independent: numeric centroidal momentum about the CoM, moved to the stance point
        p = z[nlp.Pz[nlp.F]]
        hg = pin.computeCentroidalMomentum(model, data, Q[K], V[K])
        com = pin.centerOfMass(model, data, Q[K])
        L = hg.angular + np.cross(com - p, hg.linear)
        ref = np.array([com[0] - p[0], com[1] - p[1], L[0], L[1]])
        assert np.allclose(g_nlp, ref, atol=1e-9, rtol=1e-9)
        assert np.all(out.lo[nlp.c_stitch[0]] == 0) and np.all(out.hi[nlp.c_stitch[0]] == 0)


def test_alip_tail_matches_the_alip_model(nlp, cassie):
    s = nlp.settings.whole_body.gait
    for t in (0.0, 0.12, 0.31, 0.37):
        g, _, _ = prepared(nlp, cassie, t)
        # remaining single stance on p_F after t_K, from the gait independently
        tK = nlp.wb.times[-1]                         # the knot grid hits every transition
        cyc = s.t_ss + s.t_ds
        phase = tK % cyc
        phase = 0.0 if np.isclose(phase, cyc) else phase
        rem = (s.t_ss - phase) if phase < s.t_ss - 1e-9 else (cyc - phase) + s.t_ss
        assert nlp.t_rem == pytest.approx(rem, abs=1e-8)
        model = AlipModel(mass=cassie.total_mass, height=nlp.alip_model.height)
        A, B = model.step_to_step(s.t_ss, s.t_ds)
        P = g[nlp.Pz]
        xa = g[nlp.XAz]
        assert np.allclose(xa[0], model.Ad(nlp.t_rem) @ g[nlp.XCz], atol=1e-10)
        for k in range(nlp.S - 1):
            assert np.allclose(xa[k + 1], A @ xa[k] + B @ (P[nlp.F + k + 1] - P[nlp.F + k]), atol=1e-10)
        out = NlpValues.allocate(nlp.structure)
        nlp.evaluate(g, out, derivatives=False)
        for sl in (nlp.c_stitch, nlp.c_alip0, *nlp.c_s2s):
            assert np.max(np.abs(out.c[sl[0]])) < 1e-9


def test_footstep_bookkeeping_is_fixed_across_ticks(nlp, cassie):
    structure = nlp.structure
    gait = nlp.wb.gait
    for t in np.arange(0.0, 0.85, 0.05):
        g, q, _ = prepared(nlp, cassie, float(t))
        assert nlp.structure is structure
        assert [n for _, _, n in nlp.touchdowns] == list(range(1, nlp.F + 1))
        # p_n lands within the n-th K / F knots: the one footstep column its rows carry
        assert all(n == 1 + j * nlp.F // nlp.K for j, _, n in nlp.touchdowns)
        feet = [f for _, f, _ in nlp.touchdowns]
        assert feet[0] != nlp.stance_foot and feet[-1] == nlp.stance_foot   # p_F: p_0's foot
        ph = gait.phase(float(t))
        assert nlp.stance_foot == ph.stance
        pts = cassie.contact_positions(q)
        assert np.allclose(nlp.p0, pts[2 * ph.stance:2 * ph.stance + 2].mean(0))
        # the last knot is on p_F: same phase as t, two steps on
        assert gait.phase(nlp.wb.times[-1] + 1e-9).stance == ph.stance


def test_added_rows_jacobians_match_finite_differences(nlp, cassie):
    rng = np.random.default_rng(7)
    g, _, _ = prepared(nlp, cassie, 0.1, rng)
    nlp.footholds = T.flat().footholds
    nlp.restrict((0, 0, 0))
    z = g.copy()
    z[nlp.Pz] += rng.normal(0, 0.05, (nlp.N, 3))
    out = NlpValues.allocate(nlp.structure)
    nlp.evaluate(z, out, True)
    s = nlp.structure
    C = np.zeros((s.n_con, s.n_step))
    C[s.con_rows, s.con_cols] = out.C
    rows = np.r_[np.arange(nlp.c_td[0].start, nlp.c_td[0].stop),
                 np.arange(nlp.c_stitch[0].start, nlp.c_member[0].stop)]
    cols = np.r_[nlp.wb.DQ[nlp.K], nlp.wb.DV[nlp.K], nlp.wb.DQ[6], nlp.Pd.ravel(), nlp.XCd, nlp.XAd.ravel()]
    eps = 1e-6
    trial = NlpValues.allocate(s)
    for j in cols:
        dz = np.zeros(s.n_step)
        dz[j] = eps
        nlp.evaluate(nlp.retract(z, dz), trial, False)
        fd = (trial.c[rows] - out.c[rows]) / eps
        assert np.allclose(fd, C[rows, j], atol=2e-4, rtol=1e-3), j
    nlp.restrict(None)
