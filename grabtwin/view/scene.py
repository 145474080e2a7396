"""The 3D scene, from the one URDF (grabtwin.model.urdf.urdf_string), in a
viser server.

The URDF's rigid chain (undercarriage, slew, upper carriage, luff, boom) is
a tree of viser frames whose joints are set from a frame's ``slew_angle``
and ``luff_angle``. What hangs from the first spherical joint (the ropes
and the grab) has no joint angles in the published results, only the grab's
centre of mass: the ropes are drawn as one straight cylinder from the boom-
tip sheave to the grab's hook and the grab's links hang along that line, so
the grab is where the twin has it. Its path over the last minute is drawn on
the ground (seen from above, in the GUI's top view).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

import numpy as np

COLOURS = {
    "undercarriage": (90, 90, 90),
    "upper_carriage": (235, 170, 40),
    "boom": (235, 170, 40),
    "grab": (40, 90, 200),
}
ROPE_COLOUR = (30, 30, 30)
PATH_COLOUR = (200, 40, 40)
GROUND_COLOUR = (170, 174, 180)
# The ground is a grid of lines, not a surface: a software renderer (SwiftShader)
# shades every pixel a surface covers, and a 60 m box under the machine made a
# frame cost it 42-51 ms of CPU; with the lines a frame costs 20-21 ms
# (BENCHMARKS.md, the view).
GROUND_HALF_M = 30.0
GROUND_STEP_M = 5.0
GROUND_CENTRE = (5.0, 0.0)  # under the boom's reach


def ground_lines() -> np.ndarray:
    """(n, 2, 3) segments of the ground's grid at z = 0: a square of side
    2 GROUND_HALF_M, a line every GROUND_STEP_M each way."""
    cx, cy = GROUND_CENTRE
    ticks = np.arange(-GROUND_HALF_M, GROUND_HALF_M + 1e-9, GROUND_STEP_M)
    lo, hi = -GROUND_HALF_M, GROUND_HALF_M
    lines = [((cx + t, cy + lo, 0.0), (cx + t, cy + hi, 0.0)) for t in ticks]
    lines += [((cx + lo, cy + t, 0.0), (cx + hi, cy + t, 0.0)) for t in ticks]
    return np.array(lines, dtype=np.float32)


@dataclass
class Visual:
    xyz: np.ndarray
    rpy: np.ndarray
    geometry: str  # box | cylinder | sphere
    size: dict


@dataclass
class Joint:
    name: str
    kind: str
    parent: str
    child: str
    xyz: np.ndarray
    rpy: np.ndarray
    axis: np.ndarray


@dataclass
class Urdf:
    links: dict[str, list[Visual]] = field(default_factory=dict)
    com: dict[str, np.ndarray] = field(default_factory=dict)  # link -> centre of mass in its frame
    joints: list[Joint] = field(default_factory=list)

    @property
    def root(self) -> str:
        children = {j.child for j in self.joints}
        return next(name for name in self.links if name not in children)

    def children(self, link: str) -> list[Joint]:
        return [j for j in self.joints if j.parent == link]


def _floats(text: str | None, default=(0.0, 0.0, 0.0)) -> np.ndarray:
    return np.array([float(x) for x in text.split()]) if text else np.array(default, dtype=float)


def parse_urdf(text: str) -> Urdf:
    """The links' visuals and the joints of a URDF (boxes, cylinders and
    spheres: what grabtwin writes)."""
    robot = ET.fromstring(text)
    urdf = Urdf()
    for link in robot.iter("link"):
        visuals = []
        for visual in link.findall("visual"):
            origin = visual.find("origin")
            geometry = visual.find("geometry")
            shape = geometry[0] if geometry is not None and len(geometry) else None
            if shape is None:
                continue
            size = {k: _floats(v) if k == "size" else float(v) for k, v in shape.attrib.items()}
            visuals.append(Visual(_floats(origin.get("xyz") if origin is not None else None),
                                  _floats(origin.get("rpy") if origin is not None else None), shape.tag, size))
        urdf.links[link.get("name")] = visuals
        inertial_origin = link.find("inertial/origin")
        urdf.com[link.get("name")] = _floats(inertial_origin.get("xyz") if inertial_origin is not None else None)
    for joint in robot.iter("joint"):
        origin, axis = joint.find("origin"), joint.find("axis")
        urdf.joints.append(Joint(
            joint.get("name"), joint.get("type"), joint.find("parent").get("link"), joint.find("child").get("link"),
            _floats(origin.get("xyz") if origin is not None else None),
            _floats(origin.get("rpy") if origin is not None else None),
            _floats(axis.get("xyz") if axis is not None else None, (1.0, 0.0, 0.0))))
    return urdf


def quat_axis_angle(axis, angle: float) -> np.ndarray:
    """wxyz of a rotation by angle about axis."""
    axis = np.asarray(axis, dtype=float)
    n = np.linalg.norm(axis)
    if n == 0.0:
        return np.array([1.0, 0.0, 0.0, 0.0])
    s = math.sin(angle / 2.0)
    return np.array([math.cos(angle / 2.0), *(axis / n * s)])


def quat_mul(a, b) -> np.ndarray:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw])


def quat_rpy(rpy) -> np.ndarray:
    r, p, y = rpy
    return quat_mul(quat_axis_angle((0, 0, 1), y), quat_mul(quat_axis_angle((0, 1, 0), p),
                                                            quat_axis_angle((1, 0, 0), r)))


def quat_rotate(q, v) -> np.ndarray:
    w, x, y, z = q
    u = np.array([x, y, z])
    v = np.asarray(v, dtype=float)
    return v + 2.0 * np.cross(u, np.cross(u, v) + w * v)


def quat_between(a, b) -> np.ndarray:
    """The shortest rotation taking direction a to direction b."""
    a = np.asarray(a, float) / np.linalg.norm(a)
    b = np.asarray(b, float) / np.linalg.norm(b)
    c = float(np.dot(a, b))
    if c < -0.999999:
        return np.array([0.0, 1.0, 0.0, 0.0])
    q = np.array([1.0 + c, *np.cross(a, b)])
    return q / np.linalg.norm(q)


class MachineScene:
    """The machine in a viser server's scene, moved by frames."""

    PATH_POINTS = 600

    def __init__(self, server, urdf_text: str):
        self.server = server
        self.urdf = parse_urdf(urdf_text)
        scene = server.scene
        self._joint_frames: dict[str, object] = {}
        self._transforms: dict[str, tuple[np.ndarray, np.ndarray]] = {}  # joint -> (origin xyz, origin wxyz)
        self._hang_joint: Joint | None = None
        self._hanging_links: list[str] = []
        scene.add_line_segments("/ground", points=ground_lines(), colors=GROUND_COLOUR, line_width=1.0)
        root = self.urdf.root
        self._add_link(f"/machine/{root}", root)
        self._build(root, f"/machine/{root}")
        self._add_hanging()
        self._path: list[tuple[float, float]] = []
        self._path_handle = None
        self._tip_world = None

    def _add_link(self, path: str, link: str) -> None:
        for k, v in enumerate(self.urdf.links.get(link, [])):
            colour = COLOURS.get(link, (150, 150, 150))
            kw = dict(position=tuple(v.xyz), wxyz=tuple(quat_rpy(v.rpy)), color=colour)
            name = f"{path}/visual_{k}"
            if v.geometry == "box":
                self.server.scene.add_box(name, dimensions=tuple(v.size["size"]), **kw)
            elif v.geometry == "cylinder":
                self.server.scene.add_cylinder(name, radius=v.size["radius"], height=v.size["length"], **kw)
            elif v.geometry == "sphere":
                self.server.scene.add_icosphere(name, radius=v.size["radius"], **kw)

    def _build(self, link: str, path: str) -> None:
        for joint in self.urdf.children(link):
            if joint.kind in ("spherical", "floating", "planar"):
                if self._hang_joint is None:
                    self._hang_joint = joint
                    self._collect_hanging(joint.child)
                    self._hang_parent = path
                continue
            jpath = f"{path}/{joint.name}"
            wxyz = quat_rpy(joint.rpy)
            self._transforms[joint.name] = (joint.xyz, wxyz)
            self._joint_frames[joint.name] = self.server.scene.add_frame(
                jpath, show_axes=False, position=tuple(joint.xyz), wxyz=tuple(wxyz))
            self._add_link(jpath, joint.child)
            self._build(joint.child, jpath)

    def _collect_hanging(self, link: str) -> None:
        self._hanging_links.append(link)
        for joint in self.urdf.children(link):
            self._collect_hanging(joint.child)

    def _add_hanging(self) -> None:
        """The ropes (one cylinder, scaled to the sheave-to-hook length) and
        the hanging links that are not rope (the grab), in world frames."""
        scene = self.server.scene
        self._rope = None
        self._grab = None
        if self._hang_joint is None:
            return
        radius = 0.02
        for link in self._hanging_links:
            for v in self.urdf.links.get(link, []):
                if link.startswith("rope") and v.geometry == "cylinder":
                    radius = v.size["radius"]
        # A unit-length cylinder along z, stretched by its frame's scale.
        self._rope_frame = scene.add_frame("/hanging/rope", show_axes=False)
        self._rope = scene.add_cylinder("/hanging/rope/cylinder", radius=max(radius, 0.04), height=1.0,
                                        color=ROPE_COLOUR)
        grab_link = next((ln for ln in self._hanging_links if not ln.startswith("rope")), None)
        self._grab_link = grab_link
        self._grab_com = 0.0
        if grab_link is not None:
            self._grab = scene.add_frame("/hanging/grab", show_axes=False)
            self._add_link("/hanging/grab", grab_link)
            self._grab_com = self._grab_com_offset(grab_link)

    def _grab_com_offset(self, link: str) -> float:
        """Distance from the grab's hook (its link origin) down to its centre of mass."""
        return float(np.linalg.norm(self.urdf.com.get(link, np.zeros(3))))

    def tip_world(self, slew: float, luff: float) -> np.ndarray:
        """World position of the hanging joint (the boom-tip sheave)."""
        if self._hang_joint is None:
            return np.zeros(3)
        chain = self._chain_to(self._hang_joint.parent)
        q = np.array([1.0, 0.0, 0.0, 0.0])
        p = np.zeros(3)
        for joint in chain:
            p = p + quat_rotate(q, joint.xyz)
            q = quat_mul(q, quat_rpy(joint.rpy))
            q = quat_mul(q, quat_axis_angle(joint.axis, self._angle(joint, slew, luff)))
        return p + quat_rotate(q, self._hang_joint.xyz)

    def _chain_to(self, link: str) -> list[Joint]:
        chain = []
        while True:
            joint = next((j for j in self.urdf.joints if j.child == link), None)
            if joint is None:
                return chain[::-1]
            chain.append(joint)
            link = joint.parent

    @staticmethod
    def _angle(joint: Joint, slew: float, luff: float) -> float:
        if joint.kind not in ("revolute", "continuous"):
            return 0.0
        return {"slew": slew, "luff": luff}.get(joint.name, 0.0)

    def update(self, frame: dict) -> None:
        """Move the machine to a frame (keys missing or NaN leave it as it was)."""
        slew, luff = frame.get("slew_angle", math.nan), frame.get("luff_angle", math.nan)
        if not (math.isfinite(slew) and math.isfinite(luff)):
            return
        for name, handle in self._joint_frames.items():
            joint = next(j for j in self.urdf.joints if j.name == name)
            xyz, wxyz = self._transforms[name]
            handle.wxyz = tuple(quat_mul(wxyz, quat_axis_angle(joint.axis, self._angle(joint, slew, luff))))
        grab = np.array([frame.get("grab_x", math.nan), frame.get("grab_y", math.nan), frame.get("grab_z", math.nan)])
        if self._rope is None or not np.all(np.isfinite(grab)):
            return
        tip = self.tip_world(slew, luff)
        along = grab - tip
        distance = float(np.linalg.norm(along))
        if distance < 1e-6:
            return
        down = along / distance
        q = quat_between((0.0, 0.0, -1.0), down)
        hook = tip + down * max(distance - self._grab_com, 0.0)
        self._rope_frame.position = tuple(tip)
        self._rope_frame.wxyz = tuple(q)
        length = max(float(np.linalg.norm(hook - tip)), 1e-3)
        self._rope.scale = (1.0, 1.0, length)  # about its centre: moved down by half its length
        self._rope.position = (0.0, 0.0, -length / 2.0)
        if self._grab is not None:
            self._grab.position = tuple(hook)
            self._grab.wxyz = tuple(q)

    def set_path(self, path: list[tuple[float, float]]) -> None:
        """The grab's path (x, y) drawn on the ground."""
        self._path = list(path[-self.PATH_POINTS:])
        if len(self._path) < 2:
            return
        pts = np.array(self._path, dtype=np.float32)
        segments = np.zeros((len(pts) - 1, 2, 3), dtype=np.float32)
        segments[:, 0, :2], segments[:, 1, :2] = pts[:-1], pts[1:]
        segments[:, :, 2] = 0.03
        if self._path_handle is None:
            self._path_handle = self.server.scene.add_line_segments(
                "/grab_path", points=segments, colors=PATH_COLOUR, line_width=2.0)
        else:
            self._path_handle.points = segments

    @property
    def path(self) -> list[tuple[float, float]]:
        return list(self._path)
