"""The profile's account of HPIPM's time: the BLAS probe computes a real product in the
BLASFEO HPIPM links, and the per-QP breakdown averages what it is given."""
import numpy as np
import pytest

pytest.importorskip("casadi")

from cfmpfc.commands.profile.cfmpfc import hpipm_breakdown  # noqa: E402
from cfmpfc.sqp.ocp_qp import blas_speed  # noqa: E402


def test_blas_speed_times_a_product_blasfeo_gets_right():
    b = blas_speed(n=24, repeats=3)      # raises if BLASFEO's product differs from numpy's
    assert b["n"] == 24 and b["blasfeo_gflops"] > 0 and b["numpy_gflops"] > 0


def test_hpipm_breakdown_pools_every_run():
    runs = [np.array([[1e-3, 30e-3, 2e-3, 0.0, 10]]),
            np.array([[3e-3, 50e-3, 4e-3, 8e-3, 15], [2e-3, 40e-3, 3e-3, 0.0, 15]])]
    b = hpipm_breakdown(runs)
    assert b["qps"] == 3
    assert b["pack_ms"] == pytest.approx(2.0) and b["ipm_ms"] == pytest.approx(40.0)
    assert b["recover_ms"] == pytest.approx(3.0) and b["fallback_ms"] == pytest.approx(8 / 3)
    assert b["ipm_iterations"] == pytest.approx(40 / 3)
    assert b["ms_per_iteration"] == pytest.approx(120.0 / 40)     # total time / total iterations
    assert hpipm_breakdown([np.zeros((0, 5))]) == {"qps": 0}
