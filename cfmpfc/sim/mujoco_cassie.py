"""MuJoCo Cassie: MJCF generated from the cfmpfc description, and the state conversions.

This is the one module that knows MuJoCo's conventions. Everything it returns is in
Pinocchio's: ``q = [p, quat_xyzw, joints]``, ``v = [v_lin, omega, joint rates]`` with the
free-flyer linear and angular velocity both in the pelvis (local) frame. MuJoCo's free joint
stores ``[p, quat_wxyz]`` and ``[v_lin in world, omega in body]``.

The MJCF is built from ``urdf/cassie/*.urdf`` + ``cassie.yaml`` (never hand-written), so
the MuJoCo and Pinocchio models share masses, inertias, frames and joint order. The
achilles rods are spatial tendons between the rod end sites held at the rod length by
tendon equality constraints (MuJoCo's distance constraint); the fixed-spring model welds
the springs (no joint), the spring model adds hinge springs with the YAML stiffness. Each
foot touches the ground through two spheres of the blade radius whose lowest points are
the toe and heel contact points.
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np

from cfmpfc.models.cassie import Cassie, load_cassie
from cfmpfc.models.cassie_convert import cassie_description_dir, rpy_to_rot

try:
    import mujoco
except ImportError:  # pragma: no cover - exercised only without MuJoCo
    mujoco = None

DEFAULT_TIMESTEP = 5e-4


def _require_mujoco():
    if mujoco is None:
        raise ImportError("cfmpfc.sim.mujoco_cassie needs the 'mujoco' package")


# --- state conversion (the one tested pair) -------------------------------------------

def _quat_wxyz_to_rot(qw: np.ndarray) -> np.ndarray:
    w, x, y, z = qw / np.linalg.norm(qw)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def _check_state(a, b, name_a: str, name_b: str) -> tuple[np.ndarray, np.ndarray]:
    a, b = np.asarray(a, float), np.asarray(b, float)
    if a.ndim != 1 or b.ndim != 1 or a.size < 7 or a.size != b.size + 1:
        raise ValueError(f"{name_a}/{name_b}: expected sizes (7 + n, 6 + n), got "
                         f"{a.shape} and {b.shape}")
    for arr, name in ((a, name_a), (b, name_b)):
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name}: contains NaN or inf")
    return a, b


def mujoco_to_pinocchio(qpos, qvel) -> tuple[np.ndarray, np.ndarray]:
    """MuJoCo free-joint state -> Pinocchio free-flyer (q, v); joint order shared."""
    qpos, qvel = _check_state(qpos, qvel, "qpos", "qvel")
    q, v = qpos.copy(), qvel.copy()
    q[3:7] = qpos[[4, 5, 6, 3]]
    v[0:3] = _quat_wxyz_to_rot(qpos[3:7]).T @ qvel[0:3]   # world -> body linear velocity
    return q, v


def pinocchio_to_mujoco(q, v) -> tuple[np.ndarray, np.ndarray]:
    """Pinocchio free-flyer (q, v) -> MuJoCo free-joint (qpos, qvel); inverse of above."""
    q, v = _check_state(q, v, "q", "v")
    qpos, qvel = q.copy(), v.copy()
    qpos[3:7] = q[[6, 3, 4, 5]]
    qvel[0:3] = _quat_wxyz_to_rot(qpos[3:7]) @ v[0:3]       # body -> world linear velocity
    return qpos, qvel


# --- MJCF generation ------------------------------------------------------------------

def _vec(v) -> str:
    return " ".join(f"{float(x):.12g}" for x in v)


def _quat_of(rpy) -> np.ndarray:
    """wxyz quaternion of a URDF rpy triple (Shepperd's method on the rotation matrix)."""
    R = rpy_to_rot(*rpy)
    tr = np.trace(R)
    if tr > 0:
        s = 2 * math.sqrt(tr + 1)
        return np.array([s / 4, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s,
                         (R[1, 0] - R[0, 1]) / s])
    i = int(np.argmax(np.diag(R)))
    j, k = (i + 1) % 3, (i + 2) % 3
    s = 2 * math.sqrt(1 + R[i, i] - R[j, j] - R[k, k])
    q = np.empty(4)
    q[0] = (R[k, j] - R[j, k]) / s
    q[1 + i] = s / 4
    q[1 + j] = (R[j, i] + R[i, j]) / s
    q[1 + k] = (R[k, i] + R[i, k]) / s
    return q


def _origin(elem):
    o = elem.find("origin") if elem is not None else None
    xyz = [float(x) for x in o.get("xyz", "0 0 0").split()] if o is not None else [0.0] * 3
    rpy = [float(x) for x in o.get("rpy", "0 0 0").split()] if o is not None else [0.0] * 3
    return np.array(xyz), np.array(rpy)


def _pose_attrs(el: ET.Element, xyz, rpy):
    el.set("pos", _vec(xyz))
    if np.any(np.asarray(rpy) != 0):
        el.set("quat", _vec(_quat_of(rpy)))


def _box_quat(yaw: float) -> str:
    return _vec([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


def _terrain_boxes(terrain):
    if terrain is None:
        return []
    boxes = getattr(terrain, "boxes", terrain)
    out = []
    for k, box in enumerate(boxes):
        try:
            c = np.asarray(box.center, float).reshape(3)
            s = np.asarray(box.size, float).reshape(3)
            yaw = float(getattr(box, "yaw", 0.0))
        except (AttributeError, ValueError, TypeError) as exc:
            raise ValueError(f"terrain box {k}: needs center (3,), size (3,), yaw") from exc
        if not (np.all(np.isfinite(c)) and np.all(np.isfinite(s)) and np.all(s > 0)
                and math.isfinite(yaw)):
            raise ValueError(f"terrain box {k}: non-finite or non-positive field")
        out.append((c, s, yaw))
    return out


def build_mjcf(cassie: Cassie, terrain=None, timestep: float = DEFAULT_TIMESTEP,
               visual: bool = True, friction: float = 1.0) -> str:
    """MJCF text of ``cassie`` (its URDF and YAML) standing on a ground plane + boxes."""
    _require_mujoco()
    if not (1e-4 <= timestep <= 2e-3):
        raise ValueError(f"timestep: expected 1e-4..2e-3 s, got {timestep!r}")
    desc = cassie.description
    urdf = ET.parse(cassie.urdf_path).getroot()
    links = {ln.get("name"): ln for ln in urdf.findall("link")}
    children: dict[str, list[ET.Element]] = {}
    for jt in urdf.findall("joint"):
        children.setdefault(jt.find("parent").get("link"), []).append(jt)

    root = ET.Element("mujoco", model=urdf.get("name"))
    ET.SubElement(root, "compiler", angle="radian", autolimits="true",
                  inertiafromgeom="false", meshdir=str(cassie_description_dir() / "meshes"))
    ET.SubElement(root, "option", timestep=f"{timestep:.12g}", integrator="implicitfast",
                  gravity="0 0 -9.81")
    default = ET.SubElement(root, "default")
    ET.SubElement(default, "geom", contype="0", conaffinity="0", condim="3",
                  solref="0.005 1", friction=f"{friction:.6g} 0.005 0.0001")
    ET.SubElement(default, "equality", solref="0.002 1")
    asset = ET.SubElement(root, "asset")
    world = ET.SubElement(root, "worldbody")
    ET.SubElement(world, "geom", name="ground", type="plane", size="0 0 1", conaffinity="1",
                  rgba="0.6 0.6 0.6 1")
    for k, (c, s, yaw) in enumerate(_terrain_boxes(terrain)):
        ET.SubElement(world, "geom", name=f"terrain_box_{k}", type="box", pos=_vec(c),
                      size=_vec(s / 2), quat=_box_quat(yaw), conaffinity="1",
                      rgba="0.45 0.5 0.55 1")

    meshes: dict[tuple[str, str], str] = {}
    sites: dict[str, list[tuple[str, np.ndarray]]] = {}
    for lc in desc["loop_closures"]:
        if lc["enforced"]:
            sites.setdefault(lc["frame_a"], []).append((f"{lc['name']}_a", lc["point_a"]))
            sites.setdefault(lc["frame_b"], []).append((f"{lc['name']}_b", lc["point_b"]))
    radius = float(desc["contacts"]["sole_radius"])
    feet: dict[str, list[tuple[str, np.ndarray]]] = {}
    for name, c in desc["contacts"]["points"].items():
        centre = np.asarray(c["point"], float) - radius * np.asarray(c["normal"], float)
        feet.setdefault(c["frame"], []).append((name, centre))
    joints = desc["joints"]

    def add_link(parent_el: ET.Element, name: str):
        ln = links[name]
        inert = ln.find("inertial")
        xyz, rpy = _origin(inert)
        I = {k: float(inert.find("inertia").get(k)) for k in
             ("ixx", "iyy", "izz", "ixy", "ixz", "iyz")}
        M = np.array([[I["ixx"], I["ixy"], I["ixz"]], [I["ixy"], I["iyy"], I["iyz"]],
                      [I["ixz"], I["iyz"], I["izz"]]])
        Rr = rpy_to_rot(*rpy)
        M = Rr @ M @ Rr.T
        ET.SubElement(parent_el, "inertial", pos=_vec(xyz),
                      mass=f"{float(inert.find('mass').get('value')):.12g}",
                      fullinertia=_vec([M[0, 0], M[1, 1], M[2, 2], M[0, 1], M[0, 2], M[1, 2]]))
        if visual:
            for vis in ln.findall("visual"):
                mesh = vis.find("geometry/mesh")
                fname = mesh.get("filename").rsplit("/", 1)[-1]
                scale = mesh.get("scale", "1 1 1")
                key = (fname, scale)
                if key not in meshes:
                    meshes[key] = f"{fname[:-4]}_{len(meshes)}"
                    ET.SubElement(asset, "mesh", name=meshes[key], file=fname, scale=scale,
                                  inertia="shell")
                g = ET.SubElement(parent_el, "geom", type="mesh", mesh=meshes[key],
                                  group="2", rgba="0.7 0.7 0.75 1")
                _pose_attrs(g, *_origin(vis))
        for site_name, point in sites.get(name, []):
            ET.SubElement(parent_el, "site", name=site_name, pos=_vec(point), size="0.005")
        for geom_name, centre in feet.get(name, []):
            ET.SubElement(parent_el, "geom", name=geom_name, type="sphere",
                          size=f"{radius:.12g}", pos=_vec(centre), contype="1", group="3")
        for jt in children.get(name, []):
            child = jt.find("child").get("link")
            body = ET.SubElement(parent_el, "body", name=child)
            _pose_attrs(body, *_origin(jt))
            if jt.get("type") != "fixed":
                row = joints[jt.get("name")]
                attrs = dict(name=jt.get("name"), type="hinge", axis=jt.find("axis").get("xyz"),
                             range=f"{float(row['lower']):.12g} {float(row['upper']):.12g}",
                             damping=f"{float(row['damping']):.12g}",
                             armature=f"{float(row['armature']):.12g}"
                             if cassie.settings.armature else "0")
                if row["kind"] == "spring":
                    attrs.update(stiffness=f"{float(row['stiffness']):.12g}",
                                 springref=f"{float(row['reference']):.12g}")
                ET.SubElement(body, "joint", **attrs)
            add_link(body, child)

    pelvis = ET.SubElement(world, "body", name="pelvis", pos="0 0 1")
    ET.SubElement(pelvis, "freejoint", name="root")
    add_link(pelvis, "pelvis")

    tendon = ET.SubElement(root, "tendon")
    equality = ET.SubElement(root, "equality")
    q0 = cassie.neutral()   # MuJoCo's qpos0 (free joint at the origin is irrelevant here)
    phi0 = cassie.phi(q0)
    for k, name in enumerate(cassie.loop_names):
        sp = ET.SubElement(tendon, "spatial", name=name, width="0.004")
        ET.SubElement(sp, "site", site=f"{name}_a")
        ET.SubElement(sp, "site", site=f"{name}_b")
        # Tendon equality holds L - L(qpos0) = polycoef[0]; the rod length is L(qpos0) - phi0.
        ET.SubElement(equality, "tendon", name=name, tendon1=name,
                      polycoef=_vec([-phi0[k], 0, 0, 0, 0]))
    act = ET.SubElement(root, "actuator")
    for name in cassie.motor_names:
        row = joints[name]
        lim = float(row["motor_torque_limit"])
        ET.SubElement(act, "motor", name=name, joint=name, gear=f"{float(row['gear']):.12g}",
                      ctrlrange=f"{-lim:.12g} {lim:.12g}")
    ET.indent(root)
    return ET.tostring(root, encoding="unicode") + "\n"


# --- simulator ---------------------------------------------------------------------------

class CassieSim:
    """MuJoCo Cassie stepped with joint torques; state in and out in Pinocchio convention.

    ``step(u)`` takes the 10 joint-side motor torques in ``cassie.motor_names`` order
    (the ``B u`` of the models); MuJoCo's motors take motor-side torque, so the control is
    ``u / gear`` and saturates at the motor torque limits.
    """

    def __init__(self, cassie: Cassie | None = None, terrain=None, springs: bool = False,
                 timestep: float = DEFAULT_TIMESTEP, visual: bool = False):
        _require_mujoco()
        self.cassie = cassie if cassie is not None else load_cassie(springs=springs)
        self.xml = build_mjcf(self.cassie, terrain, timestep, visual)
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        names = tuple(self.model.joint(i).name for i in range(1, self.model.njnt))
        if names != self.cassie.joint_names or self.model.nv != self.cassie.nv:
            raise ValueError("MuJoCo and Pinocchio joint orders differ")
        self.gear = self.model.actuator_gear[:, 0].copy()
        self._contact_geoms = tuple(mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, n)
                                    for n in self.cassie.contact_names)
        self._force = np.zeros(6)

    @property
    def time(self) -> float:
        return float(self.data.time)

    def reset(self, q, v=None):
        """Set the state (Pinocchio convention) and zero time and controls."""
        q = self.cassie.check_q(q)
        v = np.zeros(self.cassie.nv) if v is None else self.cassie.check_v(v)
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:], self.data.qvel[:] = pinocchio_to_mujoco(q, v)
        mujoco.mj_forward(self.model, self.data)

    def step(self, u, n: int = 1):
        """Apply joint torques ``u`` (motor order) for ``n`` time steps."""
        u = np.asarray(u, float)
        if u.shape != (self.cassie.nu,) or not np.all(np.isfinite(u)):
            raise ValueError(f"u: expected {self.cassie.nu} finite joint torques, got "
                             f"shape {u.shape}")
        self.data.ctrl[:] = u / self.gear
        mujoco.mj_step(self.model, self.data, nstep=int(n))

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """(q, v) in Pinocchio convention."""
        return mujoco_to_pinocchio(self.data.qpos, self.data.qvel)

    def loop_residual(self) -> np.ndarray:
        """Achilles rod length errors [m] as MuJoCo sees them (tendon lengths - L)."""
        return self.data.ten_length[:len(self.cassie.loop_names)] - self.cassie.loop_lengths

    def contact_forces(self) -> np.ndarray:
        """(4, 3) world-frame ground forces on the toe/heel spheres (``contact_names``)."""
        out = np.zeros((len(self._contact_geoms), 3))
        for i in range(self.data.ncon):
            con = self.data.contact[i]
            for k, g in enumerate(self._contact_geoms):
                if g in (con.geom1, con.geom2):
                    mujoco.mj_contactForce(self.model, self.data, i, self._force)
                    f = con.frame.reshape(3, 3).T @ self._force[:3]   # on geom2, world frame
                    out[k] += f if g == con.geom2 else -f
        return out


__all__ = ["CassieSim", "build_mjcf", "mujoco_to_pinocchio", "pinocchio_to_mujoco"]
