"""MechanicalModel -> URDF: the single model file both backends load.

The URDF is a user-facing artefact (open it in any URDF viewer), so it holds
visuals; it holds no collision shapes: nothing in the twin touches anything,
and PyBullet would otherwise recompute inertia from them.

Joint names are the twin's vocabulary (``JOINTS``); rope joints are
``rope_0`` (at the tip sheave) ... ``rope_{N-1}``, then the prismatic
``rope_stretch`` inside the lowest segment, then ``grab_hook`` (spherical) to
the grab; where the datasheet gives the boom a lateral stiffness, the boom
hangs on a ``boom_lateral`` hinge behind a small ``boom_root`` link the luff
turns. What URDF cannot express — the rope's axial spring, the bending
damping, slew friction, the boom's lateral spring — is applied by the twin
through the backend interface, identically for both backends (see
grabtwin.twin.forces).

The ``<mujoco>`` element is MuJoCo's URDF extension; other readers ignore it.
It keeps MuJoCo from fusing bodies, discarding visuals or re-deriving
inertia, so that it loads the same bodies PyBullet does.
"""

from __future__ import annotations

from pathlib import Path
from xml.etree import ElementTree as ET

from grabtwin.model.parameters import Body, Inertia, MechanicalModel

SLEW = "slew"
LUFF = "luff"
BOOM_LATERAL = "boom_lateral"
STRETCH = "rope_stretch"
HOOK = "grab_hook"
GRAB_LINK = "grab"
BOOM_ROOT = "boom_root"
# The link between the luff and the lateral hinge: it only turns with the
# luff (no degree of freedom of its own, so no stiff mode), and 1 kg, 1 kg m^2
# are a millionth of the boom's, below what any figure of the twin resolves.
BOOM_ROOT_BODY = Body(1.0, (0.0, 0.0, 0.0), Inertia(1.0, 1.0, 1.0))


def rope_joint_names(model: MechanicalModel) -> list[str]:
    return [f"rope_{i}" for i in range(model.segments)]


def spherical_joint_names(model: MechanicalModel) -> list[str]:
    return rope_joint_names(model) + [HOOK]


def _f(x: float) -> str:
    return repr(float(x))


def _vec(v) -> str:
    return " ".join(_f(x) for x in v)


def _inertial(link: ET.Element, body: Body) -> None:
    inertial = ET.SubElement(link, "inertial")
    ET.SubElement(inertial, "origin", xyz=_vec(body.com_m), rpy="0 0 0")
    ET.SubElement(inertial, "mass", value=_f(body.mass_kg))
    i = body.inertia
    ET.SubElement(
        inertial, "inertia",
        ixx=_f(i.ixx), iyy=_f(i.iyy), izz=_f(i.izz), ixy="0", ixz="0", iyz="0",
    )


def _visual(link: ET.Element, xyz, rpy, geometry: str, **size) -> None:
    visual = ET.SubElement(link, "visual")
    ET.SubElement(visual, "origin", xyz=_vec(xyz), rpy=_vec(rpy))
    geom = ET.SubElement(visual, "geometry")
    ET.SubElement(geom, geometry, **{k: (v if isinstance(v, str) else _f(v)) for k, v in size.items()})


def _joint(robot, name, kind, parent, child, xyz, axis=None, limit=None):
    joint = ET.SubElement(robot, "joint", name=name, type=kind)
    ET.SubElement(joint, "parent", link=parent)
    ET.SubElement(joint, "child", link=child)
    ET.SubElement(joint, "origin", xyz=_vec(xyz), rpy="0 0 0")
    if axis is not None:
        ET.SubElement(joint, "axis", xyz=_vec(axis))
    if limit is not None:
        ET.SubElement(joint, "limit", **{k: _f(v) for k, v in limit.items()})
    # Explicitly zero: no reader may add damping or friction of its own.
    ET.SubElement(joint, "dynamics", damping="0", friction="0")
    return joint


def urdf_string(model: MechanicalModel, name: str = "dwhg") -> str:
    robot = ET.Element("robot", name=name)
    ET.SubElement(
        robot, "mujoco"
    ).append(ET.Element(
        "compiler",
        discardvisual="false", fusestatic="false", inertiafromgeom="false",
        balanceinertia="false", boundmass="0", boundinertia="0", angle="radian",
    ))

    under = ET.SubElement(robot, "link", name="undercarriage")
    # The base is welded to the world; its inertia never enters the dynamics
    # but a non-zero value keeps every reader from treating it specially.
    _inertial(under, Body(1.0e4, (0.0, 0.0, 0.5), model.upper_carriage.inertia))
    _visual(under, (0, 0, 0.5), (0, 0, 0), "box", size="6 4.5 1")

    upper = ET.SubElement(robot, "link", name="upper_carriage")
    _inertial(upper, model.upper_carriage)
    _visual(upper, (-1.0, 0, model.pivot_height_m - 0.6), (0, 0, 0), "box", size="5 3.5 1.2")
    _joint(robot, SLEW, "continuous", "undercarriage", "upper_carriage", (0, 0, 0), axis=(0, 0, 1))

    boom = ET.SubElement(robot, "link", name="boom")
    _inertial(boom, model.boom)
    _visual(
        boom, (0.5 * model.boom_length_m, 0, 0), (0, 1.5707963267948966, 0), "cylinder",
        radius=0.3, length=model.boom_length_m,
    )
    compliant = model.boom_lateral_stiffness_nm_rad is not None
    _joint(
        robot, LUFF, "revolute", "upper_carriage", BOOM_ROOT if compliant else "boom",
        (model.pivot_radius_m, 0.0, model.pivot_height_m), axis=(0, -1, 0),
        # The datasheet's luff range is the machine's, the limits here only
        # keep a diverging controller from folding the boom over.
        limit={"lower": -0.1, "upper": 1.6, "effort": 1e12, "velocity": 10.0},
    )
    if compliant:
        # The luff turns a small body at the pivot, and the boom hinges on
        # it sideways (its own z axis: the tip moves across the luff plane);
        # the twin applies the spring (grabtwin.twin.forces).
        root = ET.SubElement(robot, "link", name=BOOM_ROOT)
        _inertial(root, BOOM_ROOT_BODY)
        _joint(robot, BOOM_LATERAL, "revolute", BOOM_ROOT, "boom", (0.0, 0.0, 0.0), axis=(0, 0, 1),
               limit={"lower": -0.2, "upper": 0.2, "effort": 1e12, "velocity": 10.0})

    names = rope_joint_names(model)
    parent, origin = "boom", (model.boom_length_m, 0.0, 0.0)
    for i, joint in enumerate(names):
        link = f"rope_{i}"
        lowest = i == model.segments - 1
        body = model.rope_half if lowest else model.segment
        length = 0.5 * model.segment_length_m if lowest else model.segment_length_m
        el = ET.SubElement(robot, "link", name=link)
        _inertial(el, body)
        _visual(el, (0, 0, -0.5 * length), (0, 0, 0), "cylinder", radius=model.rope_radius_m, length=length)
        # A spherical joint has no axis; naming one keeps PyBullet's parser quiet.
        _joint(robot, joint, "spherical", parent, link, origin, axis=(0, 0, 1))
        parent, origin = link, (0.0, 0.0, -length)

    end = ET.SubElement(robot, "link", name="rope_end")
    _inertial(end, model.rope_half)
    half = 0.5 * model.segment_length_m
    _visual(end, (0, 0, -0.5 * half), (0, 0, 0), "cylinder", radius=model.rope_radius_m, length=half)
    # Positive stretch lengthens the rope (axis points down the rope).
    _joint(
        robot, STRETCH, "prismatic", parent, "rope_end", origin, axis=(0, 0, -1),
        limit={"lower": -model.cable_length_m, "upper": model.cable_length_m, "effort": 1e12, "velocity": 100.0},
    )

    grab = ET.SubElement(robot, "link", name=GRAB_LINK)
    _inertial(grab, model.grab)
    t, w, h = model.grab_size_m
    _visual(grab, (0, 0, -0.5 * h), (0, 0, 0), "box", size=_vec((t, w, h)))
    _joint(robot, HOOK, "spherical", "rope_end", GRAB_LINK, (0.0, 0.0, -half), axis=(0, 0, 1))

    ET.indent(robot)
    return ET.tostring(robot, encoding="unicode", xml_declaration=False) + "\n"


def write_urdf(model: MechanicalModel, path: Path | str, name: str = "dwhg") -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text('<?xml version="1.0"?>\n' + urdf_string(model, name), encoding="utf-8")
    return path
