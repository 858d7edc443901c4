"""Terminal tables and the figure of the cabin (``--cabin`` of score, study and report)."""
from __future__ import annotations

from kinetosis_ros.cli.output import sig


def seat_table(summary):
    """rich Table of ``kinetosis score --cabin``: one row per seat, the worst marked."""
    from rich.markup import escape
    from rich.table import Table

    models = list(summary["models"])
    ref = summary["cabin"]["reference_m"]
    table = Table(title=escape(f"seats (base_link m; data moved from [{ref[0]:g}, {ref[1]:g}, "
                               f"{ref[2]:g}]); worst: {summary['worst_seat']} (by "
                               f"{summary['worst_seat_model']})"),
                  title_justify="left")
    scores = [_seat_score_keys(summary["seats"][0], m) for m in models]
    for col in ["seat", "x", "y", "z", *[f"{label} {m}" for m, (_, _, label) in zip(models, scores)],
                *[f"max {m}" for m in models], "MSDV_z", "VI %"]:
        table.add_column(col, justify="left" if col == "seat" else "right")
    for seat in summary["seats"]:
        name = seat["name"] + (" *" if seat["name"] == summary["worst_seat"] else "")
        table.add_row(escape(name), *[f"{v:+.2f}" for v in seat["position_m"]],
                      *[f"{seat[final][m]:.4g}" for m, (final, _, _) in zip(models, scores)],
                      *[f"{seat[peak][m]:.4g}" for m, (_, peak, _) in zip(models, scores)],
                      f"{seat['msdv_z']:.4g}", f"{seat['vi_pct']:.3g}")
    return table


def _seat_score_keys(seat, model):
    """(final key, max key, column label) of a model's score in a seat: FMSS, or IN1's MSI %."""
    if model in seat.get("msi_final_pct", {}):
        return "msi_final_pct", "msi_max_pct", "MSI %"
    return "fmss_final", "fmss_max", "FMSS"


def study_seats_document(cabin, run):
    """``kinetosis study --cabin`` JSON: per seat and preset the final FMSS (mean, std over the
    seeds), the reductions against the first preset, and whether the presets' ranking (the
    order of their FMSS at the CG) holds in the seat, on the means and on every seed."""
    import numpy as np

    names = list(run.names)
    cg_mean = run.fmss_final.mean(axis=1)
    order = list(np.argsort(-cg_mean))           # presets, worst first, at the CG
    seats = []
    for i, seat in enumerate(cabin.seats):
        f = run.seat_fmss_final[..., i]          # (designs, seeds)
        mean = f.mean(axis=1)
        per_seed = all(np.all(np.diff(f[order, s]) < 0) for s in range(f.shape[1]))
        entry = {
            "name": seat.name, "position_m": list(seat.position_m),
            "fmss_final_mean": {n: float(v) for n, v in zip(names, mean)},
            "fmss_final_std": {n: float(np.std(f[d], ddof=1)) if f.shape[1] > 1 else 0.0
                               for d, n in enumerate(names)},
            "reduction_pct": {n: float(100.0 * (1.0 - mean[d] / mean[0]))
                              for d, n in enumerate(names) if d},
            "ranking_ok": bool(np.all(np.diff(mean[order]) < 0)),
            "ranking_ok_every_seed": bool(per_seed),
        }
        if run.seat_fmss_linear_final is not None:
            entry["fmss_linear_final_mean"] = {
                n: float(v) for n, v in zip(names, run.seat_fmss_linear_final[..., i].mean(1))}
        if run.seat_msi_in1_final is not None:
            entry["msi_in1_final_mean_pct"] = {
                n: float(v) for n, v in zip(names, run.seat_msi_in1_final[..., i].mean(1))}
        seats.append(entry)
    by_preset = {n: [s["fmss_final_mean"][n] for s in seats] for n in names}
    doc = {
        "seats": seats,
        "cg": {"fmss_final_mean": {n: float(v) for n, v in zip(names, cg_mean)}},
        "ranking": [names[d] for d in order],
        "ranking_holds_in_every_seat": all(s["ranking_ok"] for s in seats),
        "worst_seat": {n: seats[int(np.argmax(v))]["name"] for n, v in by_preset.items()},
        "seat_spread_pct": {n: float(100.0 * (max(v) / min(v) - 1.0))
                            for n, v in by_preset.items()},
        "omega_dot": "exact (plant state derivatives)",
    }
    if run.seat_fmss_gyro_final is not None:
        diff = run.seat_fmss_gyro_final / run.seat_fmss_final - 1.0
        doc["gyro_derivative_fmss_diff_pct_max"] = float(100.0 * np.max(np.abs(diff)))
    return doc


def print_study_seats(doc):
    """Per-seat table of ``kinetosis study --cabin``."""
    import sys

    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    presets = list(doc["cg"]["fmss_final_mean"])
    lever = {p["name"]: p for p in doc.get("drb_leverage", {}).get("points", [])}
    table = Table(title=escape(
        f"FMSS after the exposure, seat by seat (mean over seeds); ranking "
        f"{' > '.join(doc['ranking'])} holds in every seat: {doc['ranking_holds_in_every_seat']}"),
        title_justify="left")
    for col in ["seat", "x", "y", "z", *presets, *[f"{p} red. %" for p in presets[1:]],
                "ranking", "roll DRB +25 %", "pitch DRB +25 %", "DRB"]:
        table.add_column(col, justify="left" if col in ("seat", "ranking", "DRB") else "right")

    def lever_cells(name):
        p = lever.get(name)
        if p is None:
            return ["", "", ""]
        return [f"{-p['reduction_pct']['roll']:+.1f}", f"{-p['reduction_pct']['pitch']:+.1f}",
                p["matters_most"]]

    table.add_row("CG", "0", "0", "0", *[f"{sig(doc['cg']['fmss_final_mean'][p])}" for p in presets],
                  *[f"{-100 * (1 - doc['cg']['fmss_final_mean'][p] / doc['cg']['fmss_final_mean'][presets[0]]):+.1f}"
                    for p in presets[1:]], "", *lever_cells("cg"))
    for s in doc["seats"]:
        table.add_row(escape(s["name"]), *[f"{v:+.2f}" for v in s["position_m"]],
                      *[f"{sig(s['fmss_final_mean'][p])}" for p in presets],
                      *[f"{-s['reduction_pct'][p]:+.1f}" for p in presets[1:]],
                      "ok" if s["ranking_ok"] else "BROKEN", *lever_cells(s["name"]))
    Console(file=sys.stdout, soft_wrap=True, width=160).print(table)
    print("worst seat: " + ", ".join(f"{p} {n}" for p, n in doc["worst_seat"].items()))


def plot_cabin(path, cabin, doc):
    """Top view of the cabin, seats coloured by their final FMSS, one panel per preset (PNG).

    Nose up, the aircraft's left on the left (seen from above): horizontal -y, vertical x.
    """
    import numpy as np

    from kinetosis_ros.cli.figures import matplotlib_pyplot

    plt = matplotlib_pyplot()
    presets = list(doc["cg"]["fmss_final_mean"])
    pos = cabin.positions_m
    fig, axes = plt.subplots(1, len(presets), figsize=(4.2 * len(presets), 5.2), sharey=True)
    axes = np.atleast_1d(axes)
    for ax, preset in zip(axes, presets):
        values = np.array([s["fmss_final_mean"][preset] for s in doc["seats"]])
        cg = doc["cg"]["fmss_final_mean"][preset]
        lo, hi = min(values.min(), cg), max(values.max(), cg)
        dots = ax.scatter(-pos[:, 1], pos[:, 0], c=values, s=520, cmap="viridis", vmin=lo,
                          vmax=hi, edgecolors="k", marker="s")
        ax.scatter([0.0], [0.0], c=[cg], s=160, cmap="viridis", vmin=lo, vmax=hi, marker="o",
                   edgecolors="k")
        ax.annotate(f"CG {sig(cg)}", (0.0, 0.0), xytext=(0, -16), textcoords="offset points",
                    ha="center", fontsize=7)
        for seat, value in zip(doc["seats"], values):
            x, y = seat["position_m"][0], -seat["position_m"][1]
            ax.annotate(f"{seat['name']}\n{sig(value)}", (y, x), xytext=(0, 15),
                        textcoords="offset points", ha="center", fontsize=7)
        worst = doc["worst_seat"][preset]
        ax.set_title(f"{preset}: worst {worst}")
        ax.set_xlabel("-y, m (aircraft's right ->)")
        ax.set_aspect("equal")
        ax.grid(True, alpha=0.3)
        span = max(1.0, float(np.max(np.abs(pos[:, 1]))) + 0.6)
        ax.set_xlim(-span, span)
        fig.colorbar(dots, ax=ax, shrink=0.7, label="FMSS after the exposure")
    axes[0].set_ylabel("x, m (forward)")
    ax0 = axes[0]
    ax0.set_ylim(float(pos[:, 0].min()) - 0.8, float(pos[:, 0].max()) + 0.8)
    fig.suptitle("Kinetosis seat by seat (top view, nose up; mean over seeds)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
