"""Tiny ASCII FBX 7.4 writer for tests: a mesh under a node transform, a bone chain, a skin
cluster and one rotation curve — enough to check the reader against known numbers."""

from __future__ import annotations

import numpy as np

KTIME = 46186158000  # FBX time units per second


def _arr(name: str, values, fmt: str = "{:.17g}") -> str:
    vals = ",".join(fmt.format(v) for v in np.asarray(values).reshape(-1))
    return f"\t\t{name}: *{np.asarray(values).size} {{\n\t\t\ta: {vals}\n\t\t}}\n"


def _p(name: str, kind: str, *vals) -> str:
    v = ",".join(f"{x:.17g}" for x in vals)
    return f'\t\t\tP: "{name}", "{name}", "", "A",{v}\n'


def fbx_text(vertices, triangles, *, unit_scale: float = 1.0, mesh_rotation=(0, 0, 0),
             mesh_scale: float = 1.0, bones=(("Hips", None, (0, 90, 0)),),
             spin: tuple[str, float] | None = None, seconds: float = 1.0,
             skin: bool = True) -> str:
    """ASCII FBX text. ``bones``: (name, parent name or None, Lcl Translation) in order;
    ``spin``: (bone, degrees) — the bone turns about its Z axis from 0 to ``degrees``
    over ``seconds``. The mesh node has Lcl Rotation ``mesh_rotation`` (degrees, XYZ)
    and uniform Lcl Scaling ``mesh_scale``; its vertices are written as given."""
    from scipy.spatial.transform import Rotation

    v = np.asarray(vertices, float)
    t = np.asarray(triangles, int)
    poly = t.copy()
    poly[:, 2] = -poly[:, 2] - 1  # the last corner of a polygon is stored as -(i + 1)
    out = ["; FBX 7.4.0 project file\n", "FBXHeaderExtension:  {\n\tFBXHeaderVersion: 1003\n"
           "\tFBXVersion: 7400\n}\n", "GlobalSettings:  {\n\tVersion: 1000\n\tProperties70:  {\n"]
    for name, val in (("UpAxis", 1), ("UpAxisSign", 1), ("FrontAxis", 2), ("FrontAxisSign", 1),
                      ("CoordAxis", 0), ("CoordAxisSign", 1)):
        out.append(f'\t\tP: "{name}", "int", "Integer", "",{val}\n')
    out.append(f'\t\tP: "UnitScaleFactor", "double", "Number", "",{unit_scale:.17g}\n')
    out.append('\t\tP: "TimeMode", "enum", "", "",6\n')  # 30 fps
    out.append("\t}\n}\nObjects:  {\n")
    out.append('\tGeometry: 100, "Geometry::body", "Mesh" {\n')
    out.append(_arr("Vertices", v))
    out.append(_arr("PolygonVertexIndex", poly, "{:d}"))
    out.append("\t}\n")
    out.append('\tModel: 200, "Model::body", "Mesh" {\n\t\tVersion: 232\n\t\tProperties70:  {\n')
    out.append(_p("Lcl Rotation", "", *mesh_rotation))
    out.append(_p("Lcl Scaling", "", mesh_scale, mesh_scale, mesh_scale))
    out.append("\t\t}\n\t}\n")
    ids = {}
    for k, (name, _parent, tr) in enumerate(bones):
        ids[name] = 300 + 2 * k
        out.append(f'\tNodeAttribute: {ids[name] + 1}, "NodeAttribute::{name}", "LimbNode" '
                   '{\n\t\tTypeFlags: "Skeleton"\n\t}\n')
        out.append(f'\tModel: {ids[name]}, "Model::{name}", "LimbNode" {{\n\t\tVersion: 232\n'
                   "\t\tProperties70:  {\n" + _p("Lcl Translation", "", *tr) + "\t\t}\n\t}\n")
    conns = ['\tC: "OO",200,0\n', '\tC: "OO",100,200\n']
    for name, parent, _tr in bones:
        conns.append(f'\tC: "OO",{ids[name]},{ids[parent] if parent else 0}\n')
        conns.append(f'\tC: "OO",{ids[name] + 1},{ids[name]}\n')
    if skin:
        # one cluster on the first bone: TransformLink = its world matrix at bind (the
        # node rest here), Transform = inverse(TransformLink) x the mesh's bind matrix
        mesh_m = np.eye(4)
        mesh_m[:3, :3] = Rotation.from_euler("xyz", mesh_rotation, degrees=True).as_matrix() \
            * mesh_scale
        link = np.eye(4)
        link[:3, 3] = bones[0][2]
        tr = np.linalg.inv(link) @ mesh_m
        out.append('\tDeformer: 400, "Deformer::Skin", "Skin" {\n\t\tVersion: 101\n\t}\n')
        out.append('\tDeformer: 401, "SubDeformer::c0", "Cluster" {\n\t\tVersion: 100\n')
        out.append(_arr("Indexes", np.arange(len(v)), "{:d}"))
        out.append(_arr("Weights", np.ones(len(v))))
        out.append(_arr("Transform", tr.T))  # FBX matrices are stored column-major
        out.append(_arr("TransformLink", link.T))
        out.append("\t}\n")
        conns += ['\tC: "OO",400,100\n', '\tC: "OO",401,400\n',
                  f'\tC: "OO",{ids[bones[0][0]]},401\n']
    if spin is not None:
        stop = int(round(seconds * KTIME))
        out.append('\tAnimationStack: 500, "AnimStack::Take 001", "" {\n\t\tProperties70:  {\n'
                   f'\t\t\tP: "LocalStop", "KTime", "Time", "",{stop}\n\t\t}}\n\t}}\n')
        out.append('\tAnimationLayer: 501, "AnimLayer::BaseLayer", "" {\n\t}\n')
        out.append('\tAnimationCurveNode: 502, "AnimCurveNode::R", "" {\n\t\tProperties70:  {\n'
                   '\t\t\tP: "d|X", "Number", "", "A",0\n\t\t\tP: "d|Y", "Number", "", "A",0\n'
                   '\t\t\tP: "d|Z", "Number", "", "A",0\n\t\t}\n\t}\n')
        out.append('\tAnimationCurve: 503, "AnimCurve::", "" {\n\t\tDefault: 0\n'
                   "\t\tKeyVer: 4008\n" + _arr("KeyTime", [0, stop], "{:d}")
                   + _arr("KeyValueFloat", [0.0, spin[1]])
                   + _arr("KeyAttrFlags", [24836], "{:d}")  # linear interpolation
                   + _arr("KeyAttrDataFloat", [0, 0, 0, 0])
                   + _arr("KeyAttrRefCount", [2], "{:d}") + "\t}\n")
        conns += ['\tC: "OO",501,500\n', '\tC: "OO",502,501\n',
                  f'\tC: "OP",502,{ids[spin[0]]}, "Lcl Rotation"\n', '\tC: "OP",503,502, "d|Z"\n']
    out.append("}\nConnections:  {\n")
    out += conns
    out.append("}\n")
    return "".join(out)
