"""The sparse SQP subproblem in stage-wise (OCP) form, solved by HPIPM's Riccati interior point.

The sparse QP of `cfmpfc.sqp.sparse_qp` (min 1/2 x'Px + q'x, l <= Ax <= u) is, for an
optimal-control transcription, an OCP QP in disguise. A :class:`StageStructure` (from the
NLP, e.g. `cfmpfc.transcription.stages`) says which step variables form the state x_k and
the input u_k of every stage, and which equality rows of A are the transition k -> k+1.
Nothing is transformed but the transitions:

- every variable of x_{k+1} is either *carried* (it is also a variable of stage k: the
  transition row is the identity, a copy) or *new*; the new ones are fixed by the
  transition rows E_k, ``A[E, new] d_new + A[E, stage k] d_k = l_E``, and ``A[E, new]``
  (square) must be invertible: x_{k+1}^new = M^{-1} (l_E - G d_k), which is HPIPM's
  explicit x_{k+1} = A_k x_k + B_k u_k + b_k. For a whole-body transcription E holds
  the inverse-dynamics rows (their v_{k+1} block is M(q)/h) and the collocation rows
  (their dq_{k+1} block is close to the identity); see `cfmpfc.transcription.stages`.
- each other row goes to the first stage holding all its variables: a box when it has a
  single nonzero (bounds divided by its coefficient), else a general row (C_k, D_k);
  infinite bounds (|b| >= 1e20) are masked out. A general *equality* row is given the
  width ``hpipm_eq_width`` (1e-6: |a'x - b| <= 1e-6, which bounds the primal residual):
  HPIPM treats lg = ug as two inequalities without interior, and with the no-slip rows
  of every stance knot the iteration stalls (MIN_STEP, stationarity residual 1e-1..1e2
  on whole-body and CF-MPFC QPs); 1e-7 of width is enough on most QPs, 1e-6 on the
  cold start of CF-MPFC (13-20 iterations, HPIPM's "robust" mode);
- variables are scaled by 1/sqrt(P_ii) (Jacobi, as `FixedPatternQp`) and general rows
  to unit infinity norm before the mapping; x and y are unscaled on the way out;
- each entry of P and q goes to the first stage holding its variables (Q_k, S_k, R_k);
  an entry between a variable of stage k only and a new variable b of x_{k+1} (a cost
  whose Jacobian spans two knots) is folded into stage k through the transition
  b = T_b [x_k; u_k] + c_b, which holds on the feasible set: P_ab z_a z_b becomes
  z_a T_b z_k + c_b P_ab z_a, the same objective there, so the same minimiser.

The OCP QP is the sparse QP with copies of the carried variables, tied by equalities:
the same minimisers, and multipliers that map back exactly (boxes: (lam_ub - lam_lb)/a,
general rows: lam_ug - lam_lg, transition rows: y_E = -M^{-T} (pi_new + the folded
entries' P_ab z_a)). `qp_residuals`
measures a solution on the sparse QP itself; the tests compare with OSQP and ProxSuite.

A solve counts as solved only when those residuals are within ``max(eps_abs,
hpipm_eq_width)`` (1e-6 for `SparseQpSettings.exact`). Any other outcome (HPIPM's
MIN_STEP stall, its iteration cap, residuals above that) hands the same sparse QP to a
second exact solver, ``hpipm_fallback`` (OSQP polished, or ProxSuite: methods without an
interior to lose on degenerate rows; `SparseQpSettings.fallback_of`), whose answer must
pass the same residual check; ``info["fallback"]`` names it, ``fallbacks`` /
``fallbacks_solved`` count it, and the result's ``solver`` reads "hpipm+osqp". A QP both
fail stays a failure (status).
Measured on CF-MPFC rollouts replayed off their own plans: HPIPM stalls (stationarity
residual ~1..1e8) on QPs ProxSuite solves, and on QPs that are infeasible (ProxSuite and
OSQP agree, an L1 phase-one LP finds 1e-4..2e-3 of violation); widening the band 10x
made some of those "solve" with a primal residual of 1e-5, so that retry is gone.

:class:`HpipmQp` has the `FixedPatternQp` interface (``update``, ``solve -> QpResult``),
so `SqpSolver` and algorithm 3 (`AdmmSqpSolver`) use it unchanged. The C glue
(``csrc/cfm_ocp.c``) is compiled once through the code cache against the HPIPM and
BLASFEO libraries of the installed casadi wheel; one ctypes call per QP, all buffers
preallocated.
"""
from __future__ import annotations

import ctypes
import pathlib
import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from cfmpfc.sqp.qp import QpResult, QpStatus

CSRC = pathlib.Path(__file__).with_name("csrc")
BIG = 1e20          # bounds beyond this are absent


# ---------------------------------------------------------------------- structure


@dataclass(frozen=True)
class StageStructure:
    """``states[k]`` / ``inputs[k]``: step-variable indices of x_k / u_k (k = 0..N);
    ``transitions[k]``: the equality rows that fix the new variables of x_{k+1}."""

    states: tuple
    inputs: tuple
    transitions: tuple

    def __post_init__(self):
        n = len(self.states)
        if n < 2 or len(self.inputs) != n or len(self.transitions) != n - 1:
            raise ValueError("StageStructure: need N+1 states and inputs and N transitions")
        for name in ("states", "inputs", "transitions"):
            object.__setattr__(self, name, tuple(np.asarray(a, np.int64).ravel()
                                                 for a in getattr(self, name)))
        for k, (x, u) in enumerate(zip(self.states, self.inputs)):
            both = np.r_[x, u]
            if len(np.unique(both)) != len(both):
                raise ValueError(f"StageStructure: stage {k} lists a variable twice")

    @property
    def N(self) -> int:
        return len(self.states) - 1


def hpipm_paths() -> tuple[pathlib.Path, pathlib.Path]:
    """(library directory, include directory) of the HPIPM and BLASFEO in casadi."""
    import casadi
    root = pathlib.Path(casadi.__file__).parent
    return root, root / "include"


def blas_speed(n: int = 64, repeats: int = 400) -> dict:
    """GFlop/s of an n x n matrix product in the BLASFEO that HPIPM links (casadi's
    wheel) and in numpy's BLAS, on one thread: HPIPM's Riccati recursion is made of such
    products, so their speed bounds its per-iteration time. The wheel's BLASFEO is built
    for a generic target (reference C kernels; 5-6 GFlop/s against numpy's 22-37 at
    n = 40-128 on this machine's AMD EPYC)."""
    libdir, _ = hpipm_paths()
    lib = ctypes.CDLL(str(libdir / "libblasfeo.so"))
    A, B = (np.asfortranarray(np.random.default_rng(k).random((n, n))) for k in (0, 1))
    C = np.zeros((n, n), order="F")
    ch, it, db = ctypes.c_char, ctypes.c_int, ctypes.c_double
    ptr = lambda a: a.ctypes.data_as(ctypes.c_void_p)  # noqa: E731
    args = [ctypes.byref(x) for x in (ch(b"N"), ch(b"N"), it(n), it(n), it(n), db(1.0))]
    args += [ptr(A), ctypes.byref(it(n)), ptr(B), ctypes.byref(it(n)), ctypes.byref(db(0.0)),
             ptr(C), ctypes.byref(it(n))]
    lib.blasfeo_blas_dgemm(*args)
    if not np.allclose(C, A @ B):
        raise RuntimeError("blas_speed: BLASFEO's product disagrees with numpy's")
    out = {"n": n}
    for name, run in (("blasfeo", lambda: lib.blasfeo_blas_dgemm(*args)),
                      ("numpy", lambda: np.matmul(A, B, out=C))):
        best = np.inf
        for _ in range(3):
            t0 = time.perf_counter()
            for _ in range(repeats):
                run()
            best = min(best, (time.perf_counter() - t0) / repeats)
        out[f"{name}_gflops"] = 2.0 * n ** 3 / best / 1e9
    return out


class _Lib:
    """The compiled glue (loaded once per process)."""

    lib = None
    record = None

    @classmethod
    def get(cls):
        if cls.lib is None:
            from cfmpfc.sqp.codegen import CodegenSettings, build_c_library
            libdir, inc = hpipm_paths()
            if not (libdir / "libhpipm.so").is_file():
                raise RuntimeError(f"HPIPM not found in {libdir} (casadi without hpipm)")
            sources = {p.name: p.read_text() for p in sorted(CSRC.glob("cfm_ocp.*"))}
            flags = ("-O2", "-fPIC", "-shared", f"-I{inc}")
            built = build_c_library(sources, "cfm_ocp", CodegenSettings(flags=flags),
                                    libs=(f"-L{libdir}", "-lhpipm", "-lblasfeo",
                                          f"-Wl,-rpath,{libdir}"))
            if built.library is None:
                raise RuntimeError(f"HPIPM glue: {built.record.message}")
            lib = built.library
            P, I = ctypes.c_void_p, ctypes.POINTER(ctypes.c_int)
            lib.cfm_ocp_create.restype = P
            lib.cfm_ocp_create.argtypes = [ctypes.c_int] + [I] * 7
            lib.cfm_ocp_sizes.argtypes = [ctypes.c_int] + [I] * 5 + [ctypes.POINTER(ctypes.c_long)]
            lib.cfm_ocp_solve.argtypes = [P, P, P, P]
            lib.cfm_ocp_free.argtypes = [P]
            cls.lib, cls.record = lib, built.record
        return cls.lib


class _Data(ctypes.Structure):
    _fields_ = [(n, ctypes.c_void_p) for n in
                ("A", "B", "b", "Q", "S", "R", "q", "r", "lb", "ub", "lb_mask", "ub_mask",
                 "C", "D", "lg", "ug", "lg_mask", "ug_mask")]


class _Out(ctypes.Structure):
    _fields_ = [(n, ctypes.c_void_p) for n in
                ("x", "u", "pi", "lam_lb", "lam_ub", "lam_lg", "lam_ug")] + \
               [("res", ctypes.c_double * 4), ("iter", ctypes.c_int), ("status", ctypes.c_int)]


class _Opts(ctypes.Structure):
    _fields_ = [("iter_max", ctypes.c_int), ("mode", ctypes.c_int), ("warm_start", ctypes.c_int),
                ("ric_alg", ctypes.c_int),
                ("tol_stat", ctypes.c_double), ("tol_eq", ctypes.c_double),
                ("tol_ineq", ctypes.c_double), ("tol_comp", ctypes.c_double),
                ("mu0", ctypes.c_double), ("reg_prim", ctypes.c_double)]


MODES = {"speed_abs": 0, "speed": 1, "balance": 2, "robust": 3}
STATUS_NAMES = {0: "success", 1: "max_iter", 2: "min_step", 3: "nan_sol", 4: "inconsistent_eq"}
RIC_ALG = 0   # classical Riccati: carried copies and hard rows leave P only semidefinite


def _ints(a):
    a = np.ascontiguousarray(a, np.intc)
    return a, a.ctypes.data_as(ctypes.POINTER(ctypes.c_int))


class OcpMap:
    """Everything structural of the sparse -> OCP mapping, computed once from the patterns
    of P (upper triangle, CSC) and A (CSC)."""

    def __init__(self, st: StageStructure, P: sp.csc_matrix, A: sp.csc_matrix):
        n, m = P.shape[0], A.shape[0]
        N = st.N
        self.N, self.n, self.m = N, n, m
        self.nx = np.array([len(x) for x in st.states])
        self.nu = np.array([len(u) for u in st.inputs])
        stage_vars = [np.r_[x, u] for x, u in zip(st.states, st.inputs)]
        pos = [dict((int(v), i) for i, v in enumerate(sv)) for sv in stage_vars]
        first = np.full(n, -1)
        for k in range(N, -1, -1):
            first[stage_vars[k]] = k
        if np.any(first < 0):
            raise ValueError(f"StageStructure: step variables {np.flatnonzero(first < 0)[:5]}... "
                             "are in no stage")
        self.first = first
        self.first_pos = np.array([pos[first[i]][i] for i in range(n)])
        Ar = A.tocsr()
        row_cols = [Ar.indices[Ar.indptr[r]:Ar.indptr[r + 1]] for r in range(m)]
        # transitions: new variables and their rows
        kind = np.zeros(m, int)                 # 0 general, 1 box, 2 transition
        self.trans = []
        for k, rows in enumerate(st.transitions):
            have = set(stage_vars[k].tolist())
            nxt = st.states[k + 1]
            new = np.array([v for v in nxt if int(v) not in have], np.int64)
            carried = np.array([i for i, v in enumerate(nxt) if int(v) in have], np.int64)
            if len(new) != len(rows):
                raise ValueError(f"StageStructure: transition {k} has {len(rows)} rows for "
                                 f"{len(new)} new variables")
            allowed = have | set(new.tolist())
            for r in rows:
                if not set(row_cols[r].tolist()) <= allowed:
                    raise ValueError(f"StageStructure: transition row {r} reaches past stage {k}")
            kind[rows] = 2
            new_pos = np.array([pos[k + 1][int(v)] for v in new], np.int64)
            self.trans.append(dict(k=k, rows=np.asarray(rows), new=new, new_pos=new_pos,
                                   carried=carried,
                                   carried_src=np.array([pos[k][int(nxt[i])] for i in carried],
                                                        np.int64)))
        # other rows: first stage that holds all their variables
        row_stage = np.full(m, -1)
        nbx, nbu, ng = [[] for _ in range(N + 1)], [[] for _ in range(N + 1)], [[] for _ in range(N + 1)]
        boxed = [set() for _ in range(N + 1)]
        self.box_rows, self.box_var, self.box_stage, self.box_slot = [], [], [], []
        for r in range(m):
            if kind[r] == 2:
                continue
            cols = row_cols[r]
            if len(cols) == 0:
                k = 0
            else:
                k = int(first[cols].max())
                while k <= N and not all(int(c) in pos[k] for c in cols):
                    k += 1
                if k > N:
                    raise ValueError(f"StageStructure: row {r} spans stages (no stage holds "
                                     "all its variables)")
            row_stage[r] = k
            if len(cols) == 1 and int(cols[0]) not in boxed[k]:
                boxed[k].add(int(cols[0]))
                kind[r] = 1
                p = pos[k][int(cols[0])]
                (nbx if p < self.nx[k] else nbu)[k].append((r, p))
            else:
                ng[k].append(r)
        self.kind, self.row_stage = kind, row_stage
        self.trans_rows = np.flatnonzero(kind == 2)
        # boxes in HPIPM order (inputs, then states) per stage
        self.idxbx = np.concatenate([[p for _, p in b] for b in nbx] + [[]]).astype(np.intc)
        self.idxbu = np.concatenate([[p - self.nx[k] for _, p in b] for k, b in enumerate(nbu)]
                                    + [[]]).astype(np.intc)
        self.nbx = np.array([len(b) for b in nbx])
        self.nbu = np.array([len(b) for b in nbu])
        self.ng = np.array([len(g) for g in ng])
        box_rows = []
        for k in range(N + 1):
            box_rows += [r for r, _ in nbu[k]] + [r for r, _ in nbx[k]]
        self.box_rows = np.array(box_rows, np.int64)
        self.gen_rows = np.array([r for g in ng for r in g], np.int64)
        # flat array sizes and stage offsets
        nx, nu = self.nx, self.nu
        nb, ngs = self.nbx + self.nbu, self.ng
        self.oQ = np.r_[0, np.cumsum(nx * nx)]
        self.oS = np.r_[0, np.cumsum(nu * nx)]
        self.oR = np.r_[0, np.cumsum(nu * nu)]
        self.ox = np.r_[0, np.cumsum(nx)]
        self.ou = np.r_[0, np.cumsum(nu)]
        self.oA = np.r_[0, np.cumsum(nx[1:] * nx[:-1])]
        self.oB = np.r_[0, np.cumsum(nx[1:] * nu[:-1])]
        self.ob = np.r_[0, np.cumsum(nx[1:])]
        self.oC = np.r_[0, np.cumsum(ngs * nx)]
        self.oD = np.r_[0, np.cumsum(ngs * nu)]
        self.og = np.r_[0, np.cumsum(ngs)]
        self.obox = np.r_[0, np.cumsum(nb)]
        self._cost_maps(P)
        self._row_maps(A, row_cols)

    def _dest(self, k, i, j):
        """Flat index of the (i, j) entry of stage k's Hessian block in the cost buffer
        [Q | S | R] (i, j positions in the stage's [x; u])."""
        nx = self.nx[k]
        if i < nx and j < nx:
            return self.oQ[k] + j * nx + i
        if i >= nx and j >= nx:
            return self.oQ[-1] + self.oS[-1] + self.oR[k] + (j - nx) * self.nu[k] + (i - nx)
        if i >= nx:                    # S is nu x nx: S[u, x]
            i, j = j, i
        return self.oQ[-1] + self.oS[k] + i * self.nu[k] + (j - nx)

    def _cost_maps(self, P):
        Pc = P.tocoo()                           # CSC data order
        src, dst = [], []
        fold = []                                # (entry, stage k, pos in stage k, new index)
        for e, (i, j) in enumerate(zip(Pc.row.tolist(), Pc.col.tolist())):
            k = int(max(self.first[i], self.first[j]))
            while True:
                pi, pj = self._pos(k, i), self._pos(k, j)
                if pi is not None and pj is not None:
                    break
                k += 1
                if k > self.N:
                    f = self._fold_of(i, j)
                    if f is None:
                        raise ValueError(f"StageStructure: Hessian entry ({i}, {j}) spans "
                                         "stages that no transition joins")
                    fold.append((e,) + f)
                    break
            if k > self.N:
                continue
            src.append(e)
            dst.append(self._dest(k, pi, pj))
            if pi != pj and not (pi >= self.nx[k]) ^ (pj >= self.nx[k]):
                src.append(e)
                dst.append(self._dest(k, pj, pi))
        self.p_src, self.p_dst = np.array(src, np.int64), np.array(dst, np.int64)
        self.n_cost = int(self.oQ[-1] + self.oS[-1] + self.oR[-1])
        self._fold_maps(fold)
        # linear term: q of states, r of inputs in one buffer [q | r]
        k = self.first
        p = self.first_pos
        isx = p < self.nx[k]
        self.g_dst = np.where(isx, self.ox[k] + p, self.ox[-1] + self.ou[k] + p - self.nx[k])

    def _fold_of(self, i, j):
        """A Hessian entry between a variable of stage k only and a new variable of
        x_{k+1}: (k, the first one's position in stage k, the second's index among the
        transition's new variables), else None."""
        for a, b in ((i, j), (j, i)):
            k = int(self.first[b]) - 1
            if k < 0:
                continue
            t = self.trans[k]
            hit = np.flatnonzero(t["new"] == b)
            pa = self._pos(k, a)
            if len(hit) and pa is not None:
                return k, pa, int(hit[0])
        return None

    def _fold_maps(self, fold):
        """Cross-stage Hessian entries P_ab (a in stage k, b new in x_{k+1}) are folded
        into stage k through the transition b = T_b [x_k; u_k] + c_b: on the feasible set
        P_ab z_a z_b = z_a T_b z_k + c_b P_ab z_a, the same objective, so the same
        minimiser; `HpipmQp._recover` gives the transition multipliers the term back."""
        self.fold = {}
        for k in sorted({f[1] for f in fold}):
            sel = [f for f in fold if f[1] == k]
            nv, nx = int(self.nx[k] + self.nu[k]), int(self.nx[k])
            ii, jj = np.meshgrid(np.arange(nv), np.arange(nv), indexing="ij")
            keep = ~((ii < nx) & (jj >= nx))          # S[u, x] once: the (u, x) entries
            dst = np.array([self._dest(k, a, b) for a, b in zip(ii[keep], jj[keep])], np.int64)
            isx = np.arange(nv) < nx
            qdst = np.where(isx, self.ox[k] + np.arange(nv),
                            self.ox[-1] + self.ou[k] + np.arange(nv) - nx)
            self.fold[k] = dict(src=np.array([f[0] for f in sel], np.int64),
                                pos=np.array([f[2] for f in sel], np.int64),
                                new=np.array([f[3] for f in sel], np.int64),
                                keep=keep, dst=dst, qdst=qdst)

    def _pos(self, k, i):
        return self._stage_pos[k].get(i)

    @property
    def _stage_pos(self):
        return self.__dict__["_sp"]

    def _row_maps(self, A, row_cols):
        N, nx, nu = self.N, self.nx, self.nu
        Ac = A.tocoo()
        rows, cols = Ac.row, Ac.col
        # general rows: C (ng x nx) and D (ng x nu) column-major
        g_stage_row = {}
        o = 0
        for k in range(N + 1):
            for i in range(self.ng[k]):
                g_stage_row[int(self.gen_rows[o + i])] = (k, i)
            o += self.ng[k]
        box_index = {int(r): i for i, r in enumerate(self.box_rows)}
        c_src, c_dst, b_src = [], [], []
        nCx = int(self.oC[-1])
        for e, (r, c) in enumerate(zip(rows.tolist(), cols.tolist())):
            kd = self.kind[r]
            if kd == 0:
                k, i = g_stage_row[r]
                p = self._stage_pos[k][c]
                ng = self.ng[k]
                if p < nx[k]:
                    c_dst.append(self.oC[k] + p * ng + i)
                else:
                    c_dst.append(nCx + self.oD[k] + (p - nx[k]) * ng + i)
                c_src.append(e)
            elif kd == 1:
                b_src.append((box_index[r], e))
        self.c_src, self.c_dst = np.array(c_src, np.int64), np.array(c_dst, np.int64)
        self.n_CD = int(self.oC[-1] + self.oD[-1])
        bs = sorted(b_src)
        self.box_coef_src = np.array([e for _, e in bs], np.int64)
        # transitions: dense M (rows x new) and G (rows x stage vars) from A's nonzeros
        self.tgroups = {}
        for t in self.trans:
            k, E = t["k"], t["rows"]
            rpos = {int(r): i for i, r in enumerate(E)}
            npos = {int(v): i for i, v in enumerate(t["new"])}
            ms, md, gs, gd = [], [], [], []
            nE, nv = len(E), int(nx[k] + nu[k])
            for e in np.flatnonzero(np.isin(rows, E)):
                r, c = int(rows[e]), int(cols[e])
                if c in npos:
                    ms.append(e)
                    md.append(npos[c] * nE + rpos[r])           # column-major nE x nE
                else:
                    gs.append(e)
                    gd.append(self._stage_pos[k][c] * nE + rpos[r])  # nE x nv column-major
            t.update(m_src=np.array(ms), m_dst=np.array(md), g_src=np.array(gs),
                     g_dst=np.array(gd), nE=nE, nv=nv)
            self.tgroups.setdefault((nE, nv), []).append(t)


def _make_map(st, P, A):
    """OcpMap with the per-stage position dictionaries attached first."""
    obj = OcpMap.__new__(OcpMap)
    obj.__dict__["_sp"] = [dict((int(v), i) for i, v in enumerate(np.r_[x, u]))
                          for x, u in zip(st.states, st.inputs)]
    OcpMap.__init__(obj, st, P, A)
    return obj


# --------------------------------------------------------------------------- solver


def qp_residuals(P_upper: sp.csc_matrix, q, A: sp.csc_matrix, l, u, x, y) -> tuple[float, float]:
    """(primal, dual) infinity-norm residuals of a solution of min 1/2 x'Px + q'x,
    l <= Ax <= u (P given by its upper triangle), with OSQP's sign convention for y
    (y > 0 at an active upper bound). The dual residual counts complementarity through
    the sign of y at each bound: y of the wrong sign on an inactive side is not
    projected away."""
    Ax = A @ x
    lo = np.where(np.abs(l) < BIG, l, -np.inf)
    hi = np.where(np.abs(u) < BIG, u, np.inf)
    prim = float(np.max(np.r_[0.0, lo - Ax, Ax - hi]))
    Px = P_upper @ x + P_upper.T @ x - P_upper.diagonal() * x
    dual = float(np.max(np.abs(Px + q + A.T @ y), initial=0.0))
    return prim, dual


class HpipmQp:
    """`FixedPatternQp`'s interface over the OCP form: ``update`` takes value arrays in
    the CSC ``data`` order of P (upper) and A, ``solve`` returns a `QpResult` with x and
    y of the sparse QP (OSQP's sign convention)."""

    def __init__(self, stages: StageStructure, P: sp.csc_matrix, q, A: sp.csc_matrix, l, u,
                 settings=None):
        from cfmpfc.sqp.sparse_qp import SparseQpSettings
        t0 = time.perf_counter()
        self.settings = settings or SparseQpSettings(backend="hpipm")
        self.n, self.m = P.shape[0], A.shape[0]
        self.P = sp.csc_matrix((P.data.astype(float).copy(), P.indices, P.indptr), shape=P.shape)
        self.A = sp.csc_matrix((A.data.astype(float).copy(), A.indices, A.indptr), shape=A.shape)
        self.map = mp = _make_map(stages, self.P, self.A)
        self._lib = _Lib.get()
        nx, nu, nbx, nbu, ng = (_ints(a) for a in (mp.nx, mp.nu, mp.nbx, mp.nbu, mp.ng))
        self._dims = (nx, nu, nbx, nbu, ng)
        sizes = (ctypes.c_long * 18)()
        if self._lib.cfm_ocp_sizes(mp.N, nx[1], nu[1], nbx[1], nbu[1], ng[1], sizes):
            raise ValueError("HpipmQp: bad stage dimensions")
        self.sizes = list(sizes)
        ix, iu = _ints(mp.idxbx), _ints(mp.idxbu)
        self._idx = (ix, iu)
        h = self._lib.cfm_ocp_create(mp.N, nx[1], nu[1], nbx[1], nbu[1], ng[1], ix[1], iu[1])
        if not h:
            raise RuntimeError("HpipmQp: cfm_ocp_create failed")
        self._h = ctypes.c_void_p(h)
        s = self.sizes
        self.buf = {"AB": np.zeros(s[0] + s[1]), "b": np.zeros(s[2]), "cost": np.zeros(mp.n_cost),
                    "qr": np.zeros(s[6] + s[7]), "lb": np.zeros(s[8]), "ub": np.zeros(s[8]),
                    "lbm": np.zeros(s[8]), "ubm": np.zeros(s[8]), "CD": np.zeros(mp.n_CD),
                    "lg": np.zeros(s[12]), "ug": np.zeros(s[12]), "lgm": np.zeros(s[12]),
                    "ugm": np.zeros(s[12]), "x": np.zeros(s[14]), "u": np.zeros(max(s[15], 1)),
                    "pi": np.zeros(s[16]), "lam_lb": np.zeros(s[8]), "lam_ub": np.zeros(s[8]),
                    "lam_lg": np.zeros(s[12]), "lam_ug": np.zeros(s[12])}
        B = self.buf
        adr = lambda a, off=0: ctypes.c_void_p(a.ctypes.data + 8 * off)  # noqa: E731
        nQ, nS = int(mp.oQ[-1]), int(mp.oS[-1])
        self._data = _Data(adr(B["AB"]), adr(B["AB"], s[0]), adr(B["b"]), adr(B["cost"]),
                           adr(B["cost"], nQ), adr(B["cost"], nQ + nS), adr(B["qr"]),
                           adr(B["qr"], s[6]), adr(B["lb"]), adr(B["ub"]), adr(B["lbm"]),
                           adr(B["ubm"]), adr(B["CD"]), adr(B["CD"], int(mp.oC[-1])),
                           adr(B["lg"]), adr(B["ug"]), adr(B["lgm"]), adr(B["ugm"]))
        self._out = _Out(adr(B["x"]), adr(B["u"]), adr(B["pi"]), adr(B["lam_lb"]),
                         adr(B["lam_ub"]), adr(B["lam_lg"]), adr(B["lam_ug"]))
        self._opts = _Opts()
        self._identity_rows()
        self._Pu, self._qu, self._Au = self.P.data.copy(), np.asarray(q, float).copy(), self.A.data.copy()
        self._l, self._u = np.asarray(l, float).copy(), np.asarray(u, float).copy()
        self._M, self._T = {}, {}
        self._pcol = np.repeat(np.arange(self.n), np.diff(self.P.indptr))
        self._pdiag = np.flatnonzero(self.P.indices == self._pcol)
        self._acol = np.repeat(np.arange(self.n), np.diff(self.A.indptr))
        self._arow = self.A.indices
        csr = np.lexsort((self._acol, self._arow))            # A's nonzeros row by row
        self._csr_order = csr
        counts = np.bincount(self._arow, minlength=self.m)
        self._csr_starts = np.r_[0, np.cumsum(counts)[:-1]][counts > 0]
        self._csr_rows = np.flatnonzero(counts > 0)
        self.d = np.ones(self.n)
        self.rs = np.ones(self.m)
        self._dirty = {"P": True, "A": True, "b": True}
        self._second = None              # the fallback solver, set up on first use
        self.fallbacks = self.fallbacks_solved = 0
        self.info = {}
        self._setup_s = time.perf_counter() - t0

    def __del__(self):
        h = getattr(self, "_h", None)
        if h is not None and _Lib.lib is not None:
            _Lib.lib.cfm_ocp_free(h)
            self._h = None

    def _identity_rows(self):
        """The carried part of every transition: identity rows of A_k / B_k (constant)."""
        mp, AB = self.map, self.buf["AB"]
        nA = self.sizes[0]
        for t in mp.trans:
            k = t["k"]
            nx1, nxk = mp.nx[k + 1], mp.nx[k]
            for i, src in zip(t["carried"], t["carried_src"]):
                if src < nxk:
                    AB[mp.oA[k] + src * nx1 + i] = 1.0
                else:
                    AB[nA + mp.oB[k] + (src - nxk) * nx1 + i] = 1.0

    # -- data -------------------------------------------------------------------------
    def update(self, Px=None, q=None, Ax=None, l=None, u=None) -> None:
        t0 = time.perf_counter()
        if (l is None) != (u is None):
            raise ValueError("HpipmQp.update: give l and u together")
        for name, v, n in (("Px", Px, self.P.nnz), ("q", q, self.n), ("Ax", Ax, self.A.nnz),
                           ("l", l, self.m), ("u", u, self.m)):
            if v is not None and np.shape(v) != (n,):
                raise ValueError(f"HpipmQp.update: {name} needs shape ({n},), got {np.shape(v)}")
        if Px is not None:
            self._Pu = np.asarray(Px, float)
            self._dirty["P"] = True
        if q is not None:
            self._qu = np.asarray(q, float)
        if Ax is not None:
            self._Au = np.asarray(Ax, float)
            self._dirty["A"] = True
        if l is not None:
            self._l, self._u = np.asarray(l, float), np.asarray(u, float)
            self._dirty["b"] = True
        self._setup_s = time.perf_counter() - t0

    def _scale(self):
        """Jacobi column scaling d_i = 1/sqrt(P_ii) (as `FixedPatternQp`: curvature from
        1e-6 on forces to 1e2 on states otherwise stalls the interior point) and rows
        scaled to unit infinity norm: the OCP is built from D P D, D q, R A D."""
        s = self.settings
        if s.column_scaling == "jacobi":
            diag = np.zeros(self.n)
            diag[self._pcol[self._pdiag]] = self._Pu[self._pdiag]
            self.d = np.where(diag >= s.scaling_floor, 1.0 / np.sqrt(np.maximum(diag, s.scaling_floor)), 1.0)
        d = self.d
        self._Ps = self._Pu * d[self.P.indices] * d[self._pcol]
        As = self._Au * d[self._acol]
        mag = np.abs(As[self._csr_order])
        rn = np.ones(self.m)
        rn[self._csr_rows] = np.maximum.reduceat(mag, self._csr_starts)
        rn = np.where(rn > 0, rn, 1.0)
        rn[self.map.kind == 1] = 1.0                   # boxes are divided by their coefficient
        self.rs = 1.0 / rn
        self._As = As * self.rs[self._arow]

    def _pack(self):
        mp, B = self.map, self.buf
        if self._dirty["P"] or self._dirty["A"]:
            self._scale()
        d, rs = self.d, self.rs
        cost_dirty = self._dirty["P"] or (mp.fold and self._dirty["A"])
        Ax = self._As
        l, u = self._l, self._u
        lo_open, hi_open = l <= -BIG, u >= BIG
        w = self.settings.hpipm_eq_width
        if w > 0:   # general equalities get a sliver of interior (module docstring)
            eq = (u - l <= 1e-12) & ~lo_open
            eq[mp.box_rows] = False
            eq[mp.trans_rows] = False
            l, u = np.where(eq, l - w, l), np.where(eq, u + w, u)
        with np.errstate(invalid="ignore"):
            l, u = l * rs, u * rs
        if self._dirty["A"]:
            B["CD"][mp.c_dst] = Ax[mp.c_src]
        # general rows
        g = mp.gen_rows
        B["lg"][:] = np.where(lo_open[g], 0.0, l[g])
        B["ug"][:] = np.where(hi_open[g], 0.0, u[g])
        B["lgm"][:] = ~lo_open[g]
        B["ugm"][:] = ~hi_open[g]
        # boxes: bounds over the coefficient
        br = mp.box_rows
        a = Ax[mp.box_coef_src]
        lo_b = np.where(lo_open[br], 0.0, l[br])
        hi_b = np.where(hi_open[br], 0.0, u[br])
        neg = a < 0
        with np.errstate(divide="ignore", invalid="ignore"):
            B["lb"][:] = np.where(neg, hi_b, lo_b) / a
            B["ub"][:] = np.where(neg, lo_b, hi_b) / a
        B["lbm"][:] = np.where(neg, ~hi_open[br], ~lo_open[br])
        B["ubm"][:] = np.where(neg, ~lo_open[br], ~hi_open[br])
        if np.any(a == 0) and np.any((B["lbm"] + B["ubm"])[a == 0] > 0):
            raise ValueError("HpipmQp: a bounded single-variable row has a zero coefficient")
        self._box_coef = a
        # transitions: x_new = M^{-1} (l_E - G [x; u])
        AB, b = B["AB"], B["b"]
        nA = self.sizes[0]
        for (nE, nv), ts in mp.tgroups.items():
            M = np.zeros((len(ts), nE * nE))
            G = np.zeros((len(ts), nE * nv))
            rhs = np.empty((len(ts), nE, nv + 1))
            for i, t in enumerate(ts):
                M[i, t["m_dst"]] = Ax[t["m_src"]]
                G[i, t["g_dst"]] = Ax[t["g_src"]]
                rhs[i, :, nv] = l[t["rows"]]
            Ms = M.reshape(len(ts), nE, nE).transpose(0, 2, 1)        # column-major -> rows
            rhs[:, :, :nv] = -G.reshape(len(ts), nv, nE).transpose(0, 2, 1)
            try:
                sol = np.linalg.solve(Ms, rhs)
            except np.linalg.LinAlgError as exc:
                raise ValueError(f"HpipmQp: a transition block is singular ({exc})") from exc
            for i, t in enumerate(ts):
                k = t["k"]
                self._M[k] = Ms[i]
                nx1, nxk = mp.nx[k + 1], mp.nx[k]
                Ak = AB[mp.oA[k]:mp.oA[k + 1]].reshape(nxk, nx1)       # column-major view
                Bk = AB[nA + mp.oB[k]:nA + mp.oB[k + 1]].reshape(mp.nu[k], nx1)
                Ak[:, t["new_pos"]] = sol[i][:, :nxk].T
                Bk[:, t["new_pos"]] = sol[i][:, nxk:nv].T
                b[mp.ob[k] + t["new_pos"]] = sol[i][:, nv]
                self._T[k] = sol[i]
        if cost_dirty:
            if mp.fold:
                B["cost"][:] = 0.0
            B["cost"][mp.p_dst] = self._Ps[mp.p_src]
        B["qr"][:] = 0.0
        B["qr"][mp.g_dst] = d * self._qu
        for k, f in mp.fold.items():        # cross-stage entries through the transition
            T = self._T[k]
            F = np.zeros((len(T[0]) - 1, len(T)))
            np.add.at(F, (f["pos"], f["new"]), self._Ps[f["src"]])
            H = F @ T[:, :-1]
            if cost_dirty:
                np.add.at(B["cost"], f["dst"], (H + H.T)[f["keep"]])
            B["qr"][f["qdst"]] += F @ T[:, -1]
        self._dirty.update(P=False, A=False, b=False)

    # -- solve ------------------------------------------------------------------------
    @property
    def residual_tol(self) -> float:
        """Residuals a solution must meet on the sparse QP to count as solved."""
        s = self.settings
        return max(s.eps_abs, s.hpipm_eq_width)

    def _current(self) -> tuple[sp.csc_matrix, sp.csc_matrix]:
        """(P upper, A) of the current data, unscaled, on the fixed patterns."""
        return (sp.csc_matrix((self._Pu, self.P.indices, self.P.indptr), shape=self.P.shape),
                sp.csc_matrix((self._Au, self.A.indices, self.A.indptr), shape=self.A.shape))

    def residuals(self, x, y) -> tuple[float, float]:
        """(primal, dual) of (x, y) on the current sparse QP (`qp_residuals`)."""
        P, A = self._current()
        return qp_residuals(P, self._qu, A, self._l, self._u, x, y)

    def solve(self, y0: np.ndarray | None = None) -> QpResult:
        """Solve the current data (``y0`` is ignored: an interior point starts afresh);
        a solve HPIPM does not finish to ``residual_tol`` goes to the fallback solver."""
        t0 = time.perf_counter()
        s = self.settings
        try:
            self._pack()
        except ValueError as exc:
            self.info = {"error": str(exc), "fallback": None}
            return QpResult(QpStatus.NUMERICAL_ERROR, None, None, np.nan, 0,
                            {"setup": self._setup_s, "solve": time.perf_counter() - t0,
                             "error": str(exc)}, "hpipm")
        o = self._opts
        o.iter_max, o.mode, o.warm_start = s.max_iter, MODES.get(s.hpipm_mode, 1), 0
        o.ric_alg = RIC_ALG
        o.tol_stat = o.tol_eq = o.tol_ineq = o.tol_comp = s.eps_abs
        o.mu0, o.reg_prim = s.hpipm_mu0, 0.0
        t1, c1 = time.perf_counter(), time.process_time()
        code = self._lib.cfm_ocp_solve(self._h, ctypes.byref(self._data),
                                       ctypes.byref(self._opts), ctypes.byref(self._out))
        iters = int(self._out.iter)
        t2, c2 = time.perf_counter(), time.process_time()
        x, y = self._recover()
        status = {0: QpStatus.SOLVED, 1: QpStatus.MAX_ITER}.get(code, QpStatus.NUMERICAL_ERROR)
        res = (np.inf, np.inf)
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
            status = QpStatus.NUMERICAL_ERROR
        elif status is QpStatus.SOLVED:
            res = self.residuals(x, y)
            if not max(res) <= self.residual_tol:
                status = QpStatus.NUMERICAL_ERROR         # not finished to tolerance
        self.info = {"hpipm_status": code, "hpipm_status_name": STATUS_NAMES.get(code, str(code)),
                     "hpipm_res": tuple(self._out.res), "ipm_iterations": iters,
                     "pack": t1 - t0, "ipm": t2 - t1,
                     "ipm_cpu": c2 - c1, "recover": time.perf_counter() - t2,
                     "eq_width": s.hpipm_eq_width, "residuals": res, "fallback": None}
        timings = {"setup": self._setup_s}
        solver = "hpipm"
        if status is not QpStatus.SOLVED and s.hpipm_fallback != "none" and self._fallback_ok():
            # an interior point stopped early is no usable inexact step (unlike ADMM's):
            # the same sparse QP goes to the second solver, checked in the same way
            t3 = time.perf_counter()
            status, x, y, it2, res = self._fallback()
            iters += it2
            timings["fallback"] = time.perf_counter() - t3
            solver = f"hpipm+{s.hpipm_fallback}"
            self.info.update(fallback=s.hpipm_fallback, fallback_status=status.value,
                             residuals=res)
        ok = status is QpStatus.SOLVED
        timings["solve"] = time.perf_counter() - t0
        return QpResult(status, x if ok else None, y if ok else None, np.nan, iters,
                        timings, solver)

    def _fallback_ok(self) -> bool:
        """Only finite data with l <= u goes to the fallback (anything else fails in it too)."""
        return bool(np.all(np.isfinite(self._Pu)) and np.all(np.isfinite(self._qu))
                    and np.all(np.isfinite(self._Au)) and not np.any(np.isnan(self._l))
                    and not np.any(np.isnan(self._u)) and not np.any(self._l > self._u))

    def _fallback(self):
        """(status, x, y, iterations, residuals) of the fallback solver on the sparse QP;
        SOLVED only when the residuals are within ``residual_tol``. Never raises."""
        from cfmpfc.sqp.sparse_qp import FixedPatternQp, SparseQpSettings
        self.fallbacks += 1
        try:
            if self._second is None:
                P, A = self._current()
                st = SparseQpSettings.fallback_of(self.settings)
                self._second = FixedPatternQp(P, self._qu, A, self._l, self._u, st)
            else:
                self._second.update(Px=self._Pu, q=self._qu, Ax=self._Au, l=self._l, u=self._u)
            r = self._second.solve()
        except Exception:  # noqa: BLE001 - a status, never an exception
            self._second = None
            return QpStatus.NUMERICAL_ERROR, None, None, 0, (np.inf, np.inf)
        if r.x is None or r.y is None:
            return r.status, None, None, r.iterations, (np.inf, np.inf)
        res = self.residuals(r.x, r.y)
        if r.status is not QpStatus.SOLVED or not max(res) <= self.residual_tol:
            # "solved inaccurate" or residuals over the tolerance: no x, so no ok status
            st = QpStatus.NUMERICAL_ERROR if r.status.ok else r.status
            return st, None, None, r.iterations, res
        self.fallbacks_solved += 1
        return QpStatus.SOLVED, r.x, r.y, r.iterations, res

    def _recover(self):
        mp, B = self.map, self.buf
        xs, us = B["x"], B["u"]
        k, p = mp.first, mp.first_pos
        isx = p < mp.nx[k]
        x = self.d * np.where(isx, xs[mp.ox[k] + np.minimum(p, mp.nx[k] - 1)],
                              us[np.minimum(mp.ou[k] + np.maximum(p - mp.nx[k], 0), len(us) - 1)])
        y = np.zeros(self.m)
        y[mp.gen_rows] = B["lam_ug"] - B["lam_lg"]
        with np.errstate(divide="ignore", invalid="ignore"):
            y[mp.box_rows] = np.where(self._box_coef != 0,
                                      (B["lam_ub"] - B["lam_lb"]) / self._box_coef, 0.0)
        pi = B["pi"]
        for t in mp.trans:
            kk = t["k"]
            rhs = pi[mp.ob[kk] + t["new_pos"]]
            f = mp.fold.get(kk)
            if f is not None:                # the folded entries' P_ab z_a, back on b
                zk = np.r_[xs[mp.ox[kk]:mp.ox[kk + 1]], us[mp.ou[kk]:mp.ou[kk + 1]]]
                rhs = rhs + np.bincount(f["new"], self._Ps[f["src"]] * zk[f["pos"]],
                                        minlength=len(rhs))
            y[t["rows"]] = -np.linalg.solve(self._M[kk].T, rhs)
        return x, y * self.rs


__all__ = ["StageStructure", "HpipmQp", "OcpMap", "qp_residuals", "hpipm_paths", "blas_speed",
           "MODES", "STATUS_NAMES"]
