"""What the generated C solver knows about one CF-MPFC problem: named arrays, constants, hash.

The C package (`cfmpfc codegen cfmpfc --solver`) runs the same real-time iteration as
:class:`cfmpfc.control.cfmpfc.CfMpfc` with OSQP (`cfmpfc.sqp.admm_sqp`): every index map
the Python driver computes once at setup (Gauss-Newton pattern of R'R, CSC orders of P
and A, membership slots, knot gathers of the function families, the dual shift) and
every constant it reads per tick (weights, nominal pose, limits, ALIP matrices, gait and
solver settings) is exported here, taken from the Python objects themselves so the two
cannot drift apart. The generator writes them as static C arrays; the ctypes binding
(`cfmpfc.control.cfmpfc_c`) recomputes :func:`layout_hash` from its own problem and the
library refuses to run for another one.

The hash covers the layout (sizes and every index array) and the constants rounded to
6 significant digits, so machine-level noise in IK poses, nominal forces or matrix
exponentials does not change it while any change of the problem does. The walking
velocity is a per-tick input (its default is exported, not hashed).
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import numpy as np

from cfmpfc.transcription.cascaded_functions import TD_AXIS, TD_ROWS
from cfmpfc.transcription.cascaded_membership import OPEN, XY_SCALE, Z_SLAB
from cfmpfc.transcription.whole_body_layout import D2_TO_PIN, D2V_TO_PIN, KIN_CON, KIN_ROWS, POS0, VEL0

VERSION = 1            # of the C API and data layout (cfm_solver.h: CFM_SOLVER_VERSION)
RUNTIME = {"VX", "VY"}  # defaults of what each tick may change (cfm_set_command): not hashed
FAMILIES = ("colloc", "dyn_full", "dyn_pass", "kin", "cost")      # whole-body, in C order
CF_FAMILIES = ("td", "stitch")


@dataclass
class SolverData:
    """``ints`` / ``doubles``: scalar constants; ``arrays``: name -> int32 or float64 array;
    ``names``: joint names (messages); ``hash``: :func:`layout_hash`."""

    ints: dict = field(default_factory=dict)
    doubles: dict = field(default_factory=dict)
    arrays: dict = field(default_factory=dict)
    names: tuple = ()
    hash: str = ""


def _block(sl) -> list[int]:
    """[row start, rows, nonzero start, nonzeros] of a (row slice, nnz slice) block."""
    return [sl[0].start, sl[0].stop - sl[0].start, sl[1].start, sl[1].stop - sl[1].start]


def check_supported(settings) -> None:
    """The C solver implements the OSQP real-time path with m = 0 (solve, project, polish)."""
    sol = settings.solver
    qp = sol.sqp.qp
    if settings.backend not in ("osqp", "c"):
        raise ValueError(f"CfmpfcSettings.backend: the C solver runs the OSQP path, got {settings.backend!r}")
    if qp.backend != "osqp":
        raise ValueError(f"SparseQpSettings.backend: the C solver embeds OSQP, got {qp.backend!r}")
    if sol.admm.iterations != 0:
        raise ValueError("AdmmSettings.iterations: the C solver implements m = 0 (solve, project, "
                         f"polish), got {sol.admm.iterations}")
    if qp.polishing or sol.polish_active_set:
        raise ValueError("SparseQpSettings.polishing / AdmmSqpSettings.polish_active_set: the "
                         "embedded OSQP has no active-set polish")
    if qp.adaptive_rho:
        raise ValueError("SparseQpSettings.adaptive_rho: the embedded OSQP keeps rho fixed")


def solver_data(nlp, solver, settings) -> SolverData:
    """The data of ``nlp`` (a `CascadedNlp`), its `AdmmSqpSolver` ``solver`` and the
    controller's `CfmpfcSettings` ``settings``."""
    check_supported(settings)
    wb, s, cs = nlp.wb, nlp.structure, nlp.settings
    ws, w, g = wb.structure, wb.settings.weights, wb.settings.gait
    if w.swing_shank:
        raise ValueError(f"CostWeights.swing_shank: the C solver has no tarsus clearance rows "
                         f"(0 for backend c), got {w.swing_shank!r}")
    K, nt, N, F, S = wb.K, wb.nt, nlp.N, nlp.F, nlp.S
    d = SolverData()
    I, D, A = d.ints, d.doubles, d.arrays
    fam = {**{k: f for k, f in wb.fn.families.items()}, **{f"cf_{k}": f for k, f in nlp.fn.families.items()}}
    I.update(VERSION=VERSION, K=K, NT=nt, NQ=wb.nq, NV=wb.nv, NU=wb.nu, N=N, F=F, S=S,
             N_VAR=nlp.n_var, N_STEP=nlp.n_step, N_RES=s.n_res, N_CON=s.n_con,
             NNZ_R=len(s.res_rows), NNZ_C=len(s.con_rows), NNZ_P=int(solver.P.nnz),
             N_GN=len(solver._e1), SLOTS=cs.slots, M_ROWS=cs.slots + 4,
             N_MEMBER=nlp.c_member[0].stop - nlp.c_member[0].start,
             NNZ_MEMBER=len(solver._slot_csc), N_CON_WB=ws.n_con, N_VAR_WB=wb.n_var,
             N_STEP_WB=wb.n_step, TD_ROWS=TD_ROWS, KIN_ROWS=KIN_ROWS, KIN_CON=KIN_CON,
             POS0=POS0, VEL0=VEL0, FIRST_STANCE=g.first_stance)
    for name in FAMILIES:
        if name in fam:
            f = fam[name]
            I[f"{name.upper()}_ROWS"], I[f"{name.upper()}_NNZ"] = f.rows, len(f.pattern[0])
    I["HAS_DYN_PASS"] = int("dyn_pass" in fam)
    if not I["HAS_DYN_PASS"]:
        I["DYN_PASS_ROWS"], I["DYN_PASS_NNZ"] = 0, 0
    for name in CF_FAMILIES:
        f = fam[f"cf_{name}"]
        I[f"{name.upper()}_NNZ"] = len(f.pattern[0])
    # row / residual blocks: [row start, rows, nnz start, nnz]
    empty = (slice(0, 0), slice(0, 0))
    blocks = {"r_cost": wb.r_cost, "r_lin": wb.r_lin, "r_swing": wb.r_swing, "r_foot": wb.r_foot,
              "r_swing_mid": wb.r_swing_mid,
              "c_init": wb.c_init, "c_colloc": wb.c_colloc, "c_dyn_full": wb.c_dyn_full,
              "c_dyn_pass": getattr(wb, "c_dyn_pass", empty), "c_kin": wb.c_kin,
              "c_joint": wb.c_joint, "c_torque": wb.c_torque, "c_fric": wb.c_fric,
              "c_stance": nlp.c_stance, "c_td": nlp.c_td, "c_stitch": nlp.c_stitch,
              "c_alip0": nlp.c_alip0, "c_member": nlp.c_member}
    A["blocks"] = np.array([_block(b) for b in blocks.values()], np.int32).ravel()
    I.update({f"B_{k.upper()}": i for i, k in enumerate(blocks)})
    A["r_alip"] = np.array([_block(b) for b in nlp.r_alip], np.int32).ravel()
    A["r_step"] = np.array([_block(b) for b in nlp.r_step], np.int32).ravel()
    A["c_s2s"] = np.array([_block(b) for b in nlp.c_s2s] or [[0, 0, 0, 0]], np.int32).ravel()
    I["N_S2S"] = len(nlp.c_s2s)
    # SQP structure (cfmpfc.sqp.sqp): residual pattern, Gauss-Newton maps, CSC of P and A
    A["res_rows"], A["res_cols"] = s.res_rows, s.res_cols
    A["gn_e1"], A["gn_e2"], A["gn_target"] = solver._e1, solver._e2, solver._ptarget
    A["gn_diag"] = solver._pdiag
    A["P_indptr"], A["P_indices"] = solver.P.indptr, solver.P.indices
    A["A_indptr"], A["A_indices"] = solver.A.indptr, solver.A.indices
    A["A_perm"] = solver._aperm
    A["slot_csc"], A["slot_row"], A["slot_var"] = solver._slot_csc, solver._slot_row, solver._slot_var
    A["member_steps"] = np.ravel(nlp.membership.steps)
    A["member_values"] = np.ravel(nlp.membership.values)
    # whole-body gathers
    A["kin_val_rows"], A["kin_con_src"] = wb._kin_val_rows, wb._kin_con_src
    A["kin_pos_src"], A["kin_pos_dst"] = wb._kin_pos_src, wb._kin_pos_dst
    A["swing_gather"], A["foot_gather"] = wb._swing_gather, wb._foot_gather
    A["kin_vel_src"], A["kin_vel_dst"], A["mid_gather"] = wb._kin_vel_src, wb._kin_vel_dst, wb._mid_gather
    A["dual_src"] = wb._dual_src
    A["fric_vals"] = wb._fric_vals
    td = fam["cf_td"]
    A["td_step"], A["td_axis"], A["td_pattern_rows"] = nlp._td_step, TD_AXIS, td.pattern[0]
    I["ST_NNZ"] = nlp._st_nnz
    I["TD_FAM_NNZ"] = nlp._td_fam_nnz
    # constants of the problem
    c = wb.cassie
    nom = wb.nominal
    A["q_nominal"], A["lambda_h_nominal"], A["lambda_c_nominal"], A["u_nominal"] = \
        nom.q, nom.lambda_h, nom.lambda_c, nom.u
    A["motor_side"] = wb.motor_side
    A["q_lower"], A["q_upper"], A["u_limit"] = c.q_lower, c.q_upper, c.u_limit
    A["w_q"], A["w_q_T"] = np.array(w.q)[D2_TO_PIN], np.array(w.q_T)[D2_TO_PIN]
    A["w_v"], A["w_v_T"] = np.array(w.v)[D2V_TO_PIN], np.array(w.v_T)[D2V_TO_PIN]
    A["w_quat"], A["w_quat_T"] = np.array(w.quat), np.array(w.quat_T)
    A["w_lam"], A["w_u"] = np.array(w.lam), np.array(w.u)
    A["alip_R"] = np.array(nlp._alip_R).ravel()
    A["step_w"] = nlp._step_w
    A["A_s2s"], A["B_s2s"] = nlp.A_s2s.ravel(), nlp.B_s2s.ravel()
    sub = nlp.subspace
    A["alip_offset"] = (2 * sub.t_s2s * sub._G @ sub.B_s2s[:, :2]).ravel()   # d_0 = M v (VelocitySubspace.d)
    A["admm_weights"] = np.asarray(settings.solver.admm.weights, float)
    wbs = wb.settings
    am = nlp.alip_model
    sq, qp, ls = settings.solver.sqp, settings.solver.sqp.qp, settings.solver.sqp.line_search
    D.update(T_SS=g.t_ss, T_DS=g.t_ds, T_START=g.t_start, DT=g.dt, T_S2S=nlp.t_s2s,
             MU=wbs.mu, PELVIS_HEIGHT=wbs.pelvis_height, STANCE_WIDTH=wbs.stance_width,
             SWING_HEIGHT=wbs.swing_height, SWING_DECAY=wbs.swing_decay,
             W_SWING=w.swing, W_FOOTHOLD=w.foothold, W_SEPARATION=w.separation,
             W_SWING_MIDPOINT=w.swing_midpoint,
             MIN_SEPARATION=wbs.min_separation, VX=wbs.velocity[0], VY=wbs.velocity[1],
             ALIP_OMEGA=am.omega, ALIP_MG=am.mass * am.gravity,
             Z_SLAB=Z_SLAB, OPEN=OPEN, XY_SCALE=XY_SCALE,
             FOOTHOLD_RADIUS=settings.foothold_radius, LIMIT_MARGIN=settings.limit_margin,
             INSIDE_TOL=settings.inside_tol, POLISH_EPS=settings.solver.polish_eps,
             MEMBERSHIP_TOL=settings.solver.membership_tol,
             SKIP_POLISH_TOL=settings.solver.skip_polish_tol,
             TOL_VIOLATION=sq.tol_violation, TOL_STEP=sq.tol_step, TOL_COST=sq.tol_cost,
             REGULARIZATION=sq.regularization, OSQP_EPS_ABS=qp.eps_abs, OSQP_EPS_REL=qp.eps_rel,
             SCALING_FLOOR=qp.scaling_floor, LS_MIN_STEP=ls.min_step,
             LS_CONTRACTION=ls.contraction, LS_GAMMA_C=ls.gamma_c, LS_THETA_MAX=ls.theta_max,
             LS_THETA_MIN=ls.theta_min, LS_ARMIJO=ls.armijo)
    I.update(ITERATIONS=settings.iterations, FIRST_ITERATIONS=settings.first_iterations,
             MAX_FOOTHOLDS=settings.max_footholds, POLISH_MAX_ITER=settings.solver.polish_max_iter,
             SQP_ITERATIONS=sq.max_iter, OSQP_ITERATIONS=qp.max_iter,
             COLUMN_SCALING=int(qp.column_scaling == "jacobi"), STABLE_TYPES=int(qp.stable_types))
    d.names = tuple(c.joint_names)
    for k, v in list(A.items()):
        a = np.asarray(v)
        A[k] = a.astype(np.int32) if a.dtype.kind in "iub" else a.astype(np.float64)
    d.hash = layout_hash(d)
    return d


def osqp_settings(settings) -> dict:
    """The OSQP settings of the real-time path, exactly as `FixedPatternQp` passes them."""
    s = settings.solver.sqp.qp
    return dict(eps_abs=s.eps_abs, eps_rel=s.eps_rel, max_iter=s.max_iter, polishing=s.polishing,
                rho=s.rho, sigma=s.sigma, alpha=s.alpha, adaptive_rho=s.adaptive_rho,
                adaptive_rho_interval=s.adaptive_rho_interval, check_termination=s.check_termination,
                scaling=s.scaling, rho_is_vec=s.rho_is_vec, eps_prim_inf=s.eps_prim_inf,
                eps_dual_inf=s.eps_dual_inf, warm_starting=True, verbose=False)


def _rounded(x: float) -> str:
    """6 significant digits: constants from iterative solves (nominal forces, posture)
    differ between CPUs in the 13th digit, and at 10 digits that flipped the hash of the
    same problem on another machine; a changed setting moves them far more."""
    return f"{float(x) + 0.0:.6g}"           # + 0.0: -0.0 and 0.0 alike


def layout_hash(data: SolverData) -> str:
    """sha256 (24 hex digits) of sizes, index arrays and constants rounded to 6 digits."""
    h = hashlib.sha256()
    for name in sorted(data.ints):
        h.update(f"{name}={data.ints[name]};".encode())
    for name in sorted(set(data.doubles) - RUNTIME):
        h.update(f"{name}={_rounded(data.doubles[name])};".encode())
    for name in sorted(data.arrays):
        a = data.arrays[name]
        h.update(f"{name}:{a.dtype.kind}{a.size}:".encode())
        if a.dtype.kind == "i":
            h.update(a.astype("<i4").tobytes())
        else:
            h.update(" ".join(_rounded(x) for x in a.tolist()).encode())
    h.update("|".join(data.names).encode())
    return h.hexdigest()[:24]


__all__ = ["SolverData", "VERSION", "check_supported", "layout_hash", "osqp_settings", "solver_data"]
