"""The CF-MPFC C package: builds with the system compiler, matches Python, committed copy is fresh
(functions and, since the committed package holds it, the C solver: its tests are in
test_codegen_cfmpfc_solver.py)."""
import pathlib
import shutil
import subprocess

import numpy as np
import pytest

from cfmpfc.commands.codegen import cfmpfc as cg

COMMITTED = pathlib.Path(__file__).resolve().parents[3] / "codegen" / "cfmpfc"
BUILT = {"example", "example_functions", "libcfmpfc_solver.so", ".gitignore"}


def package_files(root: pathlib.Path) -> list[str]:
    """The generated files of a package (build outputs left out), relative paths."""
    return sorted(str(p.relative_to(root)) for p in root.rglob("*")
                  if p.is_file() and p.suffix != ".o" and p.name not in BUILT)


@pytest.fixture(scope="module")
def package(tmp_path_factory):
    """The functions-only package (as `cfmpfc codegen cfmpfc` writes it)."""
    out = tmp_path_factory.mktemp("cfmpfc_package")
    cg.export(out)
    return out


@pytest.fixture(scope="module")
def solver_package(tmp_path_factory):
    out = tmp_path_factory.mktemp("cfmpfc_solver_package")
    cg.export(out, solver=True)
    return out


def test_package_builds_and_matches_python(package):
    if shutil.which("make") is None or shutil.which("cc") is None:
        pytest.skip("needs make and a C compiler")
    build = subprocess.run(["make", "CFLAGS=-O0", "example"], cwd=package, capture_output=True,
                           text=True, timeout=900)
    assert build.returncode == 0, build.stderr[-2000:]
    run = subprocess.run(["./example", "iterate.txt"], cwd=package, capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == 0, run.stderr
    c_out = {}
    for line in run.stdout.splitlines():
        name, knot, out, n, *vals = line.split()
        assert len(vals) == int(n)
        c_out[(name, int(knot), int(out))] = np.array(vals, float)
    py = cg.python_outputs(package)
    assert set(c_out) == set(py)
    names = {k[0] for k in py}
    assert {"wb_colloc_jac", "wb_dyn_full_jac", "wb_dyn_pass_jac", "wb_kin_jac", "wb_cost_jac",
            "cf_td_jac", "cf_stitch_jac", "wb_cost_gn"} <= names
    for key, ref in py.items():
        assert np.allclose(c_out[key], ref, rtol=1e-10, atol=1e-10), key


def test_layout_header_documents_the_problem(package):
    text = (package / "cfmpfc_layout.h").read_text()
    for token in ("CFMPFC_K 16", "CFMPFC_N 4", "CFMPFC_Z_P", "CFMPFC_ROW_STITCH", "CFMPFC_ROW_MEMBER",
                  "cf_stitch_jac(q[19], v[18], p[3])", "cfmpfc_A_s2s"):
        assert token in text, token


def test_committed_package_is_not_stale(solver_package, assert_text_close):
    """The committed package is the --solver one: the same files, the same text, numbers
    within 1e-7 relative (last-digit noise differs between machines; a change of the
    problem or of the solver sources changes structure or numbers far more)."""
    assert COMMITTED.is_dir(), "run `cfmpfc codegen cfmpfc --solver` to write codegen/cfmpfc/"
    names = package_files(solver_package)
    assert {"cfm_solver.h", "cfm_data.c", "osqp/cfmosqp_workspace.c", "ticks.txt", "iterate.txt",
            "example.c", "example_functions.c"} <= set(names)
    assert package_files(COMMITTED) == names, "regenerate with `cfmpfc codegen cfmpfc --solver`"
    for name in names:
        # ticks.txt is a rollout of the iteration-capped RTI itself (20 ticks on stones):
        # the same code on another CPU drifts to 1.7e-4 in its velocities (measured between
        # the machine that committed it and an AMD EPYC one); every other file stays at 1e-7
        atol = 1e-3 if name == "ticks.txt" else 1e-9
        assert_text_close((solver_package / name).read_text(), (COMMITTED / name).read_text(),
                          f"codegen/cfmpfc/{name} is stale: regenerate with `cfmpfc codegen cfmpfc --solver`",
                          atol=atol)
