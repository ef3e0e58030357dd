#!/usr/bin/env python3
"""Independent check of the H-Anim loaders' world joint centres (standard library only).

Reads the three real files in the repository's data/hanim/ without any of flinch's code: X3D with
xml.etree, VRML97 with a regex tokenizer and brace matching. Transforms are 4x4 row-major
matrices built from Rodrigues' formula (not quaternions), composed as the X3D Transform:
    M = T * C * R * SR * S * SR^-1 * C^-1
and a joint's world centre is M_ancestors * (translation + center).
Prints one line per joint: name, parent, x y z (metres, repr precision).
"""
import math
import os
import re
import sys
import xml.etree.ElementTree as ET

HERE = os.path.dirname(os.path.abspath(__file__))
DATA = os.path.normpath(os.path.join(HERE, "..", "..", "..", "data", "hanim"))


def mat_mul(a, b):
    return [[sum(a[i][k] * b[k][j] for k in range(4)) for j in range(4)] for i in range(4)]


def ident():
    return [[1.0 if i == j else 0.0 for j in range(4)] for i in range(4)]


def translate(v):
    m = ident()
    for i in range(3):
        m[i][3] = v[i]
    return m


def scale(v):
    m = ident()
    for i in range(3):
        m[i][i] = v[i]
    return m


def rot(r):
    x, y, z, a = r
    n = math.sqrt(x * x + y * y + z * z)
    if n == 0.0:
        assert a == 0.0
        return ident()
    x, y, z = x / n, y / n, z / n
    c, s, t = math.cos(a), math.sin(a), 1.0 - math.cos(a)
    m = ident()
    m[0][:3] = [t * x * x + c, t * x * y - s * z, t * x * z + s * y]
    m[1][:3] = [t * x * y + s * z, t * y * y + c, t * y * z - s * x]
    m[2][:3] = [t * x * z - s * y, t * y * z + s * x, t * z * z + c]
    return m


def transform(t=(0, 0, 0), r=(0, 0, 1, 0), s=(1, 1, 1), sr=(0, 0, 1, 0), c=(0, 0, 0)):
    m = translate(t)
    m = mat_mul(m, translate(c))
    m = mat_mul(m, rot(r))
    m = mat_mul(m, rot(sr))
    m = mat_mul(m, scale(s))
    m = mat_mul(m, rot((sr[0], sr[1], sr[2], -sr[3])))
    return mat_mul(m, translate([-x for x in c]))


def apply(m, p):
    return [sum(m[i][k] * p[k] for k in range(3)) + m[i][3] for i in range(3)]


def floats(s):
    return [float(x) for x in s.replace(",", " ").split()]


# ---------------------------------------------------------------- X3D
def x3d_fields(el):
    def get(name, default):
        v = el.get(name)
        return floats(v) if v is not None else default

    return dict(
        t=get("translation", (0, 0, 0)),
        r=get("rotation", (0, 0, 1, 0)),
        s=get("scale", (1, 1, 1)),
        sr=get("scaleOrientation", (0, 0, 1, 0)),
        c=get("center", (0, 0, 0)),
    )


def x3d(path):
    root = ET.parse(path).getroot()
    defs = {el.get("DEF"): el for el in root.iter() if el.get("DEF")}
    humanoid = next(root.iter("HAnimHumanoid"))
    out = []

    def visit(el, m, parent):
        if el.get("USE"):
            el = defs[el.get("USE")]
        if el.tag == "HAnimJoint":
            f = x3d_fields(el)
            centre = apply(m, [f["t"][i] + f["c"][i] for i in range(3)])
            out.append((el.get("name"), parent, centre))
            me = len(out) - 1
            m2 = mat_mul(m, transform(**f))
            for ch in el:
                visit(ch, m2, me)
        elif el.tag in ("Transform", "HAnimSite"):
            m2 = mat_mul(m, transform(**x3d_fields(el)))
            for ch in el:
                visit(ch, m2, parent)
        elif el.tag in ("HAnimSegment", "Group"):
            for ch in el:
                visit(ch, m, parent)

    hm = transform(**x3d_fields(humanoid))
    for ch in humanoid:
        if ch.tag == "HAnimJoint" and ch.get("containerField", "skeleton") in ("skeleton", "children"):
            visit(ch, hm, None)
    return out


# ---------------------------------------------------------------- VRML97
TOKEN = re.compile(r'\s+|,|#[^\n]*|"(?:[^"\\]|\\.)*"|[{}\[\]]|[^\s,{}\[\]"#]+', re.S)


def tokens(text):
    return [t for t in TOKEN.findall(text) if t.strip() and t != "," and not t.startswith("#")]


def vrml(path):
    toks = tokens(open(path, encoding="utf-8").read())
    # Skip PROTO declarations: PROTO name [ ... ] { ... }
    i, scene = 0, []
    while i < len(toks):
        if toks[i] == "PROTO":
            i += 2
            for open_, close in (("[", "]"), ("{", "}")):
                assert toks[i] == open_
                depth = 0
                while True:
                    depth += toks[i] == open_
                    depth -= toks[i] == close
                    i += 1
                    if depth == 0:
                        break
        else:
            scene.append(toks[i])
            i += 1

    # Tiny tree builder: node = (type, def, {field: value}); value = list of numbers/strings/nodes.
    pos = 0

    def node():
        nonlocal pos
        d = None
        if scene[pos] == "DEF":
            d = scene[pos + 1]
            pos += 2
        if scene[pos] == "USE":
            pos += 2
            return ("USE", scene[pos - 1], {})
        typ = scene[pos]
        assert scene[pos + 1] == "{"
        pos += 2
        fields = {}
        while scene[pos] != "}":
            name = scene[pos]
            pos += 1
            fields[name] = value()
        pos += 1
        return (typ, d, fields)

    def value():
        nonlocal pos
        t = scene[pos]
        if t == "[":
            pos += 1
            items = []
            while scene[pos] != "]":
                if scene[pos] in ("DEF", "USE") or scene[pos + 1] == "{":
                    items.append(node())
                else:
                    items.append(scene[pos])
                    pos += 1
            pos += 1
            return items
        if t.startswith('"'):
            pos += 1
            return [t[1:-1]]
        if re.match(r"[-+.\d]", t):
            items = []
            while re.match(r"[-+.\d]", scene[pos]):
                items.append(float(scene[pos]))
                pos += 1
            return items
        if t in ("TRUE", "FALSE", "NULL"):
            pos += 1
            return [t]
        return [node()]

    top = []
    while pos < len(scene):
        top.append(node())
    humanoid = next(n for n in top if n[0] == "HAnimHumanoid")
    out = []

    def fields(f):
        return dict(
            t=f.get("translation", (0, 0, 0)),
            r=f.get("rotation", (0, 0, 1, 0)),
            s=f.get("scale", (1, 1, 1)),
            sr=f.get("scaleOrientation", (0, 0, 1, 0)),
            c=f.get("center", (0, 0, 0)),
        )

    def visit(n, m, parent):
        typ, _, f = n
        if typ == "HAnimJoint":
            ff = fields(f)
            centre = apply(m, [ff["t"][i] + ff["c"][i] for i in range(3)])
            out.append((f["name"][0], parent, centre))
            me = len(out) - 1
            m2 = mat_mul(m, transform(**ff))
            for ch in f.get("children", []):
                visit(ch, m2, me)
        elif typ in ("Transform", "HAnimSite"):
            m2 = mat_mul(m, transform(**fields(f)))
            for ch in f.get("children", []):
                visit(ch, m2, parent)
        elif typ in ("HAnimSegment", "Group"):
            for ch in f.get("children", []):
                visit(ch, m, parent)

    hm = transform(**fields(humanoid[2]))
    for ch in humanoid[2]["skeleton"]:
        visit(ch, hm, None)
    return out


def main():
    files = sys.argv[1:] or [
        "KoreanCharacter01Jin.x3d",
        "HAnimSpecificationLOA3Invisible.x3d",
        "DiamondManLOA-0.wrl",
    ]
    for name in files:
        path = os.path.join(DATA, name)
        joints = vrml(path) if name.endswith(".wrl") else x3d(path)
        print(f"== {name}: {len(joints)} joints")
        for jname, parent, c in joints:
            pname = joints[parent][0] if parent is not None else "-"
            print(f"{jname} {pname} {c[0]!r} {c[1]!r} {c[2]!r}")


if __name__ == "__main__":
    main()
