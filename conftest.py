"""The suite runs numpy's x86-64-v3 (AVX2) kernels on every x86 CPU, AVX-512 ones included.

numpy picks its vector kernels when it is imported, AVX-512 ones where the CPU has them,
and their results differ from the AVX2 kernels' in the last digits. A walk is chaotic:
last-digit differences grow to centimetres within a second, so a closed loop that crosses
the stairs on one CPU fell on another (the ALIP MPFC + OSC stairs walk: crossed without
AVX-512, off a tread at 4.4 s with it, crossed again with this pin). Set here, before
anything imports numpy, it reaches the xdist workers and every subprocess a test starts.
An explicit ``NPY_DISABLE_CPU_FEATURES`` in the environment is left as it is.
"""
import os
import sys
import warnings

AVX512_FEATURES = "X86_V4 AVX512_ICL AVX512_SPR"     # numpy's AVX-512 dispatch targets

if "NPY_DISABLE_CPU_FEATURES" not in os.environ:
    os.environ["NPY_DISABLE_CPU_FEATURES"] = AVX512_FEATURES
    if "numpy" in sys.modules:
        warnings.warn("conftest: numpy was imported before the AVX-512 pin; this process "
                      "keeps the kernels it chose (xdist workers and subprocesses get the pin)")
