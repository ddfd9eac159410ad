"""The root conftest's pin: numpy's AVX-512 kernels are off in the test processes, so
closed-loop outcomes repeat on CPUs with and without AVX-512 (see ../conftest.py)."""
import os
import platform
import subprocess
import sys

import pytest

TARGETS = ("X86_V4", "AVX512_ICL", "AVX512_SPR")       # numpy's AVX-512 dispatch targets
PROBE = ("from numpy._core._multiarray_umath import __cpu_features__ as f;"
         f"print(any(f.get(n) for n in {TARGETS!r}))")


def _child(env) -> str:
    return subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True,
                          check=True, env=env).stdout.strip()


@pytest.mark.skipif(platform.machine().lower() not in ("x86_64", "amd64"),
                    reason="numpy's AVX-512 dispatch exists on x86-64 only")
def test_numpy_avx512_kernels_are_off_in_the_suite_and_its_subprocesses():
    pinned = os.environ.get("NPY_DISABLE_CPU_FEATURES", "").split()
    if not set(TARGETS) <= set(pinned):
        pytest.skip("NPY_DISABLE_CPU_FEATURES was set outside the suite without the pin")
    from numpy._core._multiarray_umath import __cpu_features__
    assert not any(__cpu_features__.get(n) for n in TARGETS)
    assert _child(dict(os.environ)) == "False"
    # the pin is what does it: without it a child on an AVX-512 CPU gets those kernels
    flags = open("/proc/cpuinfo").read().split() if os.path.exists("/proc/cpuinfo") else []
    if all(f in flags for f in ("avx512f", "avx512cd", "avx512bw", "avx512dq", "avx512vl")):
        env = {k: v for k, v in os.environ.items() if k != "NPY_DISABLE_CPU_FEATURES"}
        assert _child(env) == "True"
