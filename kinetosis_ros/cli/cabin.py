"""Terminal tables and the figure of the cabin (``--cabin`` of score, study and report)."""
from __future__ import annotations


def seat_table(summary):
    """rich Table of ``kinetosis score --cabin``: one row per seat, the worst marked."""
    from rich.markup import escape
    from rich.table import Table

    models = list(summary["models"])
    ref = summary["cabin"]["reference_m"]
    table = Table(title=escape(f"seats (base_link m; data moved from [{ref[0]:g}, {ref[1]:g}, "
                               f"{ref[2]:g}]); worst: {summary['worst_seat']}"),
                  title_justify="left")
    for col in ["seat", "x", "y", "z", *[f"FMSS {m}" for m in models],
                *[f"max {m}" for m in models], "MSDV_z", "VI %"]:
        table.add_column(col, justify="left" if col == "seat" else "right")
    for seat in summary["seats"]:
        name = seat["name"] + (" *" if seat["name"] == summary["worst_seat"] else "")
        table.add_row(escape(name), *[f"{v:+.2f}" for v in seat["position_m"]],
                      *[f"{seat['fmss_final'][m]:.4g}" for m in models],
                      *[f"{seat['fmss_max'][m]:.4g}" for m in models],
                      f"{seat['msdv_z']:.4g}", f"{seat['vi_pct']:.3g}")
    return table
