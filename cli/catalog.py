"""`instructionet catalog`: every brick shape with its id, LDraw part, snaps and symmetry."""

from __future__ import annotations

import argparse


def add_commands(subparsers: argparse._SubParsersAction) -> None:
    """The `catalog` command."""
    p = subparsers.add_parser("catalog", help="list every brick shape in the catalog")
    p.set_defaults(func=_catalog)


def _catalog(args: argparse.Namespace) -> int:
    from common.bricks.catalog import all_shapes
    from common.bricks.shape import Polarity

    header = ("id", "name", "ldraw", "description", "studs", "anti", "sym")
    rows = []
    for s in all_shapes():
        studs = int((s.snap_polarities == Polarity.STUD).sum())
        anti = int((s.snap_polarities == Polarity.ANTI_STUD).sum())
        rows.append(
            (
                str(s.class_id),
                s.name,
                s.ldraw_part,
                s.description,
                str(studs),
                str(anti),
                str(len(s.symmetry)),
            )
        )
    widths = [max(len(r[i]) for r in (header, *rows)) for i in range(len(header))]
    numeric = {0, 4, 5, 6}
    for row in (header, *rows):
        cells = [
            c.rjust(w) if i in numeric else c.ljust(w)
            for i, (c, w) in enumerate(zip(row, widths, strict=True))
        ]
        print("  ".join(cells).rstrip())
    print(f"{len(rows)} shapes; studs/anti = stud and anti-stud snaps, sym = size of the symmetry set")
    return 0
