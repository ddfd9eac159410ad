"""A decided footstep (its foot lands at knot 1) on a tilted foothold, in C and Python: only
the plane row restricts it, so the exact membership correction is the weighted projection
onto that plane (DAQP in Python, closed form in C); both give the same iterates."""
import numpy as np

from cfmpfc.control.cfmpfc import CfMpfc, CfmpfcSettings, plan_state_at
from cfmpfc.terrain import ConvexFoothold, FootholdSet
from cfmpfc.terrain import terrain as T
from cfmpfc.transcription.cascaded import CascadedNlp
from tests.control import test_cfmpfc_c as base

cassie, settings, library = base.cassie, base.settings, base.library      # the fixtures


def test_decided_footstep_on_a_tilted_foothold_c_equals_python(cassie, settings, library):
    slope = np.deg2rad(2.0)
    tilted = ConvexFoothold.rectangle([0.2, 0.0, 0.0], 3.0, 2.0,
                                      normal=(np.sin(slope), 0.0, np.cos(slope)))
    fs = FootholdSet([tilted])
    nlp = CascadedNlp(cassie, T.flat(), settings)
    nlp_c = CascadedNlp(cassie, T.flat(), settings, nlp.wb.fn, nlp.fn)
    py, cc = CfMpfc(nlp), CfMpfc(nlp_c, CfmpfcSettings(backend="c", c_library=library))
    q = cassie.nominal_configuration(stance_width=0.2, pelvis_height=0.95)
    v, t, rows, decided = np.zeros(cassie.nv), 0.0, [], []
    for _ in range(7):                                      # t = 0.25: the right foot lands at knot 1
        rows += base.replay(py, cc, [(t, q, v)], fs)
        decided.append(nlp.decided)
        t += 0.05
        q, v = plan_state_at(py.plan, cassie.model, t)
    base.check_same(rows)
    assert decided[5] == (1,) and all(d == () for k, d in enumerate(decided) if k != 5)
    a, b, _ = rows[5]
    for tick in (a, b):
        p1 = tick.plan.footsteps[1]
        assert abs(tilted.normal @ p1 - tilted.offset) < 1e-9   # on the plane, exactly
    assert a.admm.correction > 0
