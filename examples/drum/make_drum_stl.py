"""Write drum.stl: the cylindrical hull of the rotating drum, as an ASCII STL mesh.

The axis is y; the hull runs from y = 0 to y = LENGTH (the flat end caps are primitive
walls in in.drum). Run: ``python make_drum_stl.py [drum.stl]``.
"""

from __future__ import annotations

import math
import sys

RADIUS = 0.030   # m, inner radius of the drum
LENGTH = 0.016   # m, axial length
SEGMENTS = 48    # facets around the circumference (x2 triangles)


def facets(radius: float = RADIUS, length: float = LENGTH, segments: int = SEGMENTS):
    """Triangles of the hull, with normals pointing into the drum (towards the axis)."""
    for k in range(segments):
        a0 = 2 * math.pi * k / segments
        a1 = 2 * math.pi * (k + 1) / segments
        p00 = (radius * math.cos(a0), 0.0, radius * math.sin(a0))
        p01 = (radius * math.cos(a0), length, radius * math.sin(a0))
        p10 = (radius * math.cos(a1), 0.0, radius * math.sin(a1))
        p11 = (radius * math.cos(a1), length, radius * math.sin(a1))
        am = 0.5 * (a0 + a1)
        n = (-math.cos(am), 0.0, -math.sin(am))
        yield n, (p00, p10, p11)
        yield n, (p00, p11, p01)


def stl_text(**kw) -> str:
    lines = ["solid drum"]
    for n, tri in facets(**kw):
        lines.append("  facet normal %.9e %.9e %.9e" % n)
        lines.append("    outer loop")
        for p in tri:
            lines.append("      vertex %.9e %.9e %.9e" % p)
        lines.append("    endloop")
        lines.append("  endfacet")
    lines.append("endsolid drum")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    path = sys.argv[1] if len(sys.argv) > 1 else "drum.stl"
    with open(path, "w") as fh:
        fh.write(stl_text())
