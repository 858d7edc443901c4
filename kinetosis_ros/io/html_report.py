"""Self-contained HTML pages of scored flights, fleets and the paper report.

One file per page, nothing fetched when it opens: plotly.js (from the ``plotly`` wheel) is
inlined, figures of the paper report are embedded as PNG data URIs, and the data are a JSON
block the page's own script turns into plots.  Why plotly: zoom, pan, hover read-out and
linked axes come built in, its JavaScript ships inside a Python wheel (no npm, no network at
build or view time) and it renders as SVG, so it works in headless browsers without a GPU.
Its cost is size: plotly.min.js is ~4.8 MB, the same for every page; the data of a flight add
a few hundred kB whatever its length (min/max envelope, ``io.envelope``).

Pages take their series generically from a score result: every ``"<group>/<name>"`` key of
``ScoreResult.envelope`` becomes trace ``<name>`` of plot ``<group>`` (FMSS, conflict, and
whatever other models add, e.g. MSI or seats), 3-column series as x/y/z.

Every page sets ``document.body.dataset.rendered`` to the number of plots drawn once its
script ran (the browser test waits for it).
"""
from __future__ import annotations

import base64
import html
import json
import math
import re
from pathlib import Path

import numpy as np

from kinetosis_ros.contract import IN1_MODEL

GROUP_LABELS = {
    "fmss": ("FMSS", "FMSS (0-20)"),
    "conflict": ("Conflict dv, head frame E", "dv (m/s^2)"),
    "msi": ("Motion sickness incidence", "MSI (%)"),
}
"""Title and y-axis label per series group; groups not listed show their own name."""


def group_labels(group):
    """(title, y label) of a series group; ``seats_<model>`` is the score of every seat (FMSS,
    or MSI % for IN1)."""
    if group.startswith("seats_"):
        if group[6:] == IN1_MODEL:
            return f"MSI per seat ({IN1_MODEL} model)", "MSI (%)"
        return f"FMSS per seat ({group[6:]} model)", "FMSS (0-20)"
    return GROUP_LABELS.get(group, (group, group))

AXES = "xyz"
SIGNIFICANT = 6  # digits of plotted values: far below a pixel, keeps the page small

_APP_JS = r"""
(function () {
  const data = JSON.parse(document.getElementById('kinetosis-data').textContent);
  const byGroup = {};
  let rendered = 0;
  function render(spec) {
    const div = document.getElementById(spec.id);
    if (!div || div.dataset.plotted) return;
    div.dataset.plotted = '1';
    const traces = spec.traces.map(t => ({type: t.type || 'scatter', mode: t.mode || 'lines',
      name: t.name, x: t.x, y: t.y, line: {width: 1.2}}));
    const layout = {title: {text: spec.title, font: {size: 15}}, margin: {l: 60, r: 20, t: 40, b: 80},
      xaxis: {title: {text: spec.xlabel || 'time from first sample (s)'}, type: spec.xtype || 'linear'},
      yaxis: {title: {text: spec.ylabel || ''}, type: spec.ytype || 'linear'},
      legend: {orientation: 'h', y: -0.28}, height: spec.height || 360};
    Plotly.newPlot(div, traces, layout, {responsive: true, displaylogo: false});
    rendered += 1;
    document.body.dataset.rendered = String(rendered);
    if (spec.link) {  // zoom one time axis of a flight, the others follow
      (byGroup[spec.link] = byGroup[spec.link] || []).push(div);
      div.on('plotly_relayout', ev => {
        if (div.dataset.syncing) return;
        const range = ev['xaxis.range[0]'] !== undefined ? [ev['xaxis.range[0]'], ev['xaxis.range[1]']]
          : ev['xaxis.range'] ? ev['xaxis.range'] : (ev['xaxis.autorange'] ? null : undefined);
        if (range === undefined) return;
        byGroup[spec.link].forEach(other => {
          if (other === div) return;
          other.dataset.syncing = '1';
          const upd = range ? {'xaxis.range': range} : {'xaxis.autorange': true};
          Plotly.relayout(other, upd).then(() => delete other.dataset.syncing);
        });
      });
    }
  }
  function renderSection(section) {
    data.plots.filter(p => p.section === section).forEach(render);
  }
  data.plots.filter(p => !p.section).forEach(render);
  document.querySelectorAll('details[data-section]').forEach(d => {
    d.addEventListener('toggle', () => { if (d.open) renderSection(d.dataset.section); });
  });
  function openHash() {
    const target = location.hash && document.getElementById(location.hash.slice(1));
    if (target && target.tagName === 'DETAILS') { target.open = true; renderSection(target.dataset.section); }
  }
  window.addEventListener('hashchange', openHash);
  openHash();
  window.kinetosisRenderAll = function () {
    document.querySelectorAll('details[data-section]').forEach(d => { d.open = true; });
    data.plots.forEach(render);
    return rendered;
  };
  document.querySelectorAll('table.sortable th').forEach((th, col) => {
    th.addEventListener('click', () => {
      const table = th.closest('table'), body = table.tBodies[0];
      const asc = th.dataset.sort !== 'asc';
      table.querySelectorAll('th').forEach(h => delete h.dataset.sort);
      th.dataset.sort = asc ? 'asc' : 'desc';
      const key = tr => { const c = tr.cells[col]; const v = c.dataset.value;
        return v !== undefined ? parseFloat(v) : c.textContent.trim().toLowerCase(); };
      const rows = Array.from(body.rows).sort((a, b) => {
        const ka = key(a), kb = key(b);
        if (typeof ka === 'number' && typeof kb === 'number') {
          if (isNaN(ka)) return 1; if (isNaN(kb)) return -1; return asc ? ka - kb : kb - ka; }
        return asc ? String(ka).localeCompare(String(kb)) : String(kb).localeCompare(String(ka));
      });
      rows.forEach(r => body.appendChild(r));
    });
  });
  document.body.dataset.rendered = String(rendered);
  document.body.dataset.ready = '1';
})();
"""

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:1.5em auto;max-width:1200px;
padding:0 1em;color:#222}
h1{font-size:1.5em}h2{font-size:1.2em;margin-top:1.6em;border-bottom:1px solid #ddd}
table{border-collapse:collapse;margin:.6em 0;font-size:.9em}
th,td{border:1px solid #ccc;padding:.25em .6em;text-align:right}th{background:#f3f3f3}
td:first-child,th:first-child,td:not([data-value]){text-align:left}
table.sortable th{cursor:pointer}table.sortable th[data-sort=asc]::after{content:" \\25B2"}
table.sortable th[data-sort=desc]::after{content:" \\25BC"}
.bad{color:#b00020;font-weight:600}.note{color:#555;font-size:.9em}
.plot{width:100%;min-height:340px}img.figure{max-width:100%;border:1px solid #eee;margin:.5em 0}
details{margin:.4em 0;border:1px solid #ddd;padding:.3em .6em}summary{cursor:pointer;font-weight:600}
code{background:#f6f6f6;padding:0 .2em}
"""


def write_replacing(path, text):
    """Write ``text`` to ``path`` through a temporary file renamed over it: a reader never sees
    half a page (for outputs regenerated in place, like ``kinetosis report``'s)."""
    import os
    import tempfile

    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; a report is for everyone
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def plotly_js() -> str:
    """plotly.min.js as the ``plotly`` wheel ships it (read as a file: importing plotly's
    Python API would cost ~50 MB of memory for nothing)."""
    from importlib.resources import files

    return (files("plotly") / "package_data" / "plotly.min.js").read_text(encoding="utf-8")


# ---------------------------------------------------------------------------------------------
# building blocks
# ---------------------------------------------------------------------------------------------
def esc(value) -> str:
    return html.escape(str(value), quote=True)


def fmt(value, digits=4) -> str:
    """Significant digits for tables; None/NaN as an em dash."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return f"{float(value):.{digits}g}"
    return str(value)


def table(header, rows, sortable=False, cls=None) -> str:
    """HTML table; a cell is text or ``(text, sort_value)`` (numbers sort numerically)."""
    classes = " ".join(c for c in ("sortable" if sortable else "", cls or "") if c)
    out = [f'<table class="{classes}">' if classes else "<table>", "<thead><tr>"]
    out += [f"<th>{esc(h)}</th>" for h in header]
    out.append("</tr></thead><tbody>")
    for row in rows:
        out.append("<tr>")
        for cell in row:
            if isinstance(cell, tuple):
                text, key = cell
                key = "NaN" if key is None or not math.isfinite(float(key)) else repr(float(key))
                out.append(f'<td data-value="{key}">{text}</td>')
            else:
                out.append(f"<td>{cell}</td>")
        out.append("</tr>")
    out.append("</tbody></table>")
    return "".join(out)


def _numbers(values) -> str:
    """A JSON array of floats at SIGNIFICANT digits (NaN/Inf as null)."""
    return "[" + ",".join(f"{v:.{SIGNIFICANT}g}" if math.isfinite(v) else "null"
                          for v in np.asarray(values, float).tolist()) + "]"


class _Raw(str):
    """Pre-serialised JSON (a numbers array) inside a document passed to :func:`_json`."""


def _json(obj) -> str:
    if isinstance(obj, _Raw):
        return str(obj)
    if isinstance(obj, dict):
        return "{" + ",".join(f"{json.dumps(str(k))}:{_json(v)}" for k, v in obj.items()) + "}"
    if isinstance(obj, (list, tuple)):
        return "[" + ",".join(_json(v) for v in obj) + "]"
    if isinstance(obj, (float, np.floating)):
        return json.dumps(float(obj)) if math.isfinite(obj) else "null"
    if isinstance(obj, np.integer):
        return str(int(obj))
    return json.dumps(obj)


def trace(name, x, y, **extra):
    return {"name": name, "x": _Raw(_numbers(x)), "y": _Raw(_numbers(y)), **extra}


def page(title, body, plots, subtitle=None) -> str:
    """The whole HTML document: CSS, body, data, plotly.js and the page script, inline."""
    data = _json({"plots": plots}).replace("</", "<\\/")  # no "</script>" inside the block
    head = f"<h1>{esc(title)}</h1>" + (f'<p class="note">{subtitle}</p>' if subtitle else "")
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
            f"<title>{esc(title)}</title><style>{_CSS}</style></head><body data-rendered=\"0\">"
            f"{head}{body}"
            f"<script type=\"application/json\" id=\"kinetosis-data\">{data}</script>"
            f"<script>{plotly_js()}</script><script>{_APP_JS}</script></body></html>\n")


def plot_div(plot_id) -> str:
    return f'<div class="plot" id="{esc(plot_id)}"></div>'


# ---------------------------------------------------------------------------------------------
# one flight
# ---------------------------------------------------------------------------------------------
def series_plots(display, prefix, section=None):
    """Plot specs from ``{"<group>/<name>": Envelope}``, one plot per group, in key order."""
    groups = {}
    for key, env in display.items():
        if "/" not in key:
            continue
        group, name = key.split("/", 1)
        groups.setdefault(group, []).append((name, env))
    known = list(GROUP_LABELS)
    order = sorted(groups, key=lambda g: known.index(g) if g in known else len(known))
    plots = []
    for group in order:
        members = groups[group]
        title, ylabel = group_labels(group)
        traces = []
        for name, env in members:
            cols = env.values.shape[0]
            for c in range(cols):
                suffix = "" if cols == 1 else f" {AXES[c]}" if cols == 3 else f" [{c}]"
                traces.append(trace(f"{name}{suffix}", env.t_s[c], env.values[c]))
        plots.append({"id": f"{prefix}-{re.sub(r'[^A-Za-z0-9_-]', '_', group)}", "title": title,
                      "ylabel": ylabel, "traces": traces, "link": prefix, "section": section})
    return plots


def display_of(result):
    """The envelopes of a score result; the picked series when it has none (older results)."""
    if result.envelope:
        return result.envelope
    from kinetosis_ros.io.envelope import EnvelopeBuilder

    out = {}
    for key, values in result.series.items():
        if key != "t_s":
            b = EnvelopeBuilder(10 ** 9)
            b.push(result.series["t_s"], values)
            out[key] = b.result()
    return out


def summary_tables(s) -> str:
    """Per-model results, MSDV/VI and any further scalar results the summary carries."""
    models = s.get("models", [])
    rows = []
    for m in models:
        rows.append([esc(m), fmt(s["fmss_final"][m]), fmt(s["fmss_max"][m]),
                     " ".join(f"{v:+.3g}" for v in s["conflict_final"][m]),
                     " ".join(f"{v:.3g}" for v in s["conflict_rms"][m]),
                     fmt(s.get("conflict_max_norm", {}).get(m))])
    out = table(["model", "FMSS final", "FMSS max", "conflict final x y z (m/s^2)",
                 "conflict RMS x y z (m/s^2)", "max |dv| (m/s^2)"], rows)
    out += table(["MSDV_z (m/s^1.5)", "VI (%)", "duration (s)", "samples"],
                 [[fmt(s.get("msdv_z")), fmt(s.get("vi_pct")), fmt(s.get("duration_s")),
                   fmt(s.get("samples"))]])
    known = {"bag", "topic", "source", "samples", "grid_samples", "duration_s", "dt_s", "models",
             "fmss_final", "fmss_max", "conflict_final", "conflict_rms", "conflict_max_norm",
             "msdv_z", "vi_pct", "quality", "out", "plot", "html"}
    extra = [[esc(path), esc(fmt(v))] for key, value in s.items() if key not in known
             and not _is_records(value) for path, v in _flatten(key, value)]
    if extra:
        out += "<h2>Further results</h2>" + table(["result", "value"], extra)
    for key, value in s.items():  # e.g. "seats": one row per seat
        if key not in known and _is_records(value):
            header = [p for p, _ in _flatten("", value[0])]
            rows = [[esc(fmt(v)) for _, v in _flatten("", r)] for r in value]
            out += f"<h2>{esc(key)}</h2>" + table([h.lstrip(".") for h in header], rows)
    return out


def _is_records(value):
    return isinstance(value, list) and bool(value) and all(isinstance(v, dict) for v in value)


def _flatten(key, value):
    if isinstance(value, dict):
        for k, v in value.items():
            yield from _flatten(f"{key}.{k}", v)
    elif isinstance(value, (list, tuple)) and all(isinstance(v, (int, float)) for v in value):
        yield key, " ".join(fmt(v) for v in value)
    elif isinstance(value, (int, float, str, bool)) or value is None:
        yield key, value


def quality_table(q) -> str:
    """Data quality of the scored input: rate, gaps, drops, truncation, notes."""
    def flag(bad, text):
        return f'<span class="bad">{esc(text)}</span>' if bad else esc(text)

    streams = q.get("streams") or {"input": q}
    rows = []
    for topic, r in streams.items():
        rows.append([esc(topic), fmt(r.get("samples")), fmt(r.get("rate_hz")),
                     fmt(r.get("median_rate_hz")), flag(r.get("gaps", 0) > 0, fmt(r.get("gaps"))),
                     fmt(r.get("longest_gap_s")),
                     flag(r.get("dropped_samples", 0) > 0, fmt(r.get("dropped_samples"))),
                     flag(r.get("nonfinite_samples", 0) > 0, fmt(r.get("nonfinite_samples")))])
    out = table(["stream", "samples", "grid rate (Hz)", "median rate (Hz)", "gaps",
                 "longest gap (s)", "dropped samples", "NaN/Inf dropped"], rows)
    out += table(["truncated bag"], [[flag(q.get("truncated"), fmt(bool(q.get("truncated"))))]])
    gaps = q.get("first_gaps") or []
    if gaps:
        out += "<p>First gaps: " + ", ".join(
            f"{g['length_s']:.3g} s at {g['t_s']:.4g} s" for g in gaps[:20]) + "</p>"
    for note in q.get("notes", []):
        out += f'<p class="note">note: {esc(note)}</p>'
    if q.get("warning"):
        out += f'<p class="bad">warning: {esc(q["warning"])}</p>'
    return out


def flight_body(summary, display, prefix="flight", section=None):
    """(HTML, plot specs) of one scored flight."""
    plots = series_plots(display, prefix, section)
    body = (summary_tables(summary) + "<h2>Time series</h2>"
            + '<p class="note">Drag to zoom (the time axes of one flight zoom together), '
              'double-click to reset. Long flights are drawn as a min/max envelope: every peak '
              'is kept.</p>'
            + "".join(plot_div(p["id"]) for p in plots)
            + "<h2>Data quality</h2>" + quality_table(summary["quality"]))
    return body, plots


def flight_page(result) -> str:
    """The page of one scored bag (``kinetosis score BAG --html``)."""
    s = result.summary
    body, plots = flight_body(s, display_of(result))
    subtitle = (f"topic <code>{esc(s['topic'])}</code>, {fmt(s['duration_s'])} s, "
                f"{fmt(s['quality']['rate_hz'])} Hz, models {esc(', '.join(s['models']))}")
    return page(f"kinetosis score: {s['bag']}", body, plots, subtitle)


# ---------------------------------------------------------------------------------------------
# a fleet
# ---------------------------------------------------------------------------------------------
def fleet_page(rows, models, title="kinetosis score: fleet") -> str:
    """Sortable table of flights, each linking to its own section (plots drawn on opening).

    ``rows``: summaries as ``score_many`` returns them, each with a ``"display"`` dict of
    envelopes (see :func:`display_of`) or an ``"error"``.
    """
    header = ["#", "bag", "topic", "duration (s)", *[f"FMSS final {m}" for m in models],
              *[f"FMSS max {m}" for m in models], "MSDV_z", "VI (%)", "rate (Hz)", "gaps",
              "dropped", "status"]
    trows, sections, plots = [], [], []
    for i, r in enumerate(rows):
        anchor = f"flight-{i}"
        link = f'<a href="#{anchor}">{esc(r["bag"])}</a>'
        if "error" in r:
            trows.append([(str(i), i), link, "", ("", None), *[("", None)] * (2 * len(models)),
                          ("", None), ("", None), ("", None), ("", None), ("", None),
                          '<span class="bad">error</span>'])
            sections.append(f'<details id="{anchor}" data-section="{anchor}"><summary>'
                            f'{i}: {esc(r["bag"])}: error</summary><p class="bad">'
                            f'{esc(r["error"])}</p></details>')
            continue
        q = r["quality"]
        status = "truncated" if q["truncated"] else "ok"
        trows.append([(str(i), i), link, esc(r["topic"]), (fmt(r["duration_s"]), r["duration_s"]),
                      *[(fmt(r["fmss_final"][m]), r["fmss_final"][m]) for m in models],
                      *[(fmt(r["fmss_max"][m]), r["fmss_max"][m]) for m in models],
                      (fmt(r["msdv_z"]), r["msdv_z"]), (fmt(r["vi_pct"]), r["vi_pct"]),
                      (fmt(q["rate_hz"]), q["rate_hz"]), (str(q["gaps"]), q["gaps"]),
                      (str(q["dropped_samples"]), q["dropped_samples"]),
                      status if status == "ok" else f'<span class="bad">{status}</span>'])
        summary = {k: v for k, v in r.items() if k != "display"}
        body, flight_plots = flight_body(summary, r.get("display", {}), anchor, section=anchor)
        plots += flight_plots
        sections.append(f'<details id="{anchor}" data-section="{anchor}"><summary>{i}: '
                        f'{esc(r["bag"])}</summary>{body}</details>')
    ok = [r for r in rows if "error" not in r]
    overview = {"id": "fleet-overview", "title": "Final FMSS per flight", "xlabel": "flight #",
                "ylabel": "FMSS (0-20)", "height": 300,
                "traces": [trace(m, [i for i, r in enumerate(rows) if "error" not in r],
                                 [r["fmss_final"][m] for r in ok], mode="markers")
                           for m in models]}
    failed = len(rows) - len(ok)
    body = (f"<p>{len(rows)} bags, {len(ok)} scored, "
            + (f'<span class="bad">{failed} failed</span>' if failed else "0 failed")
            + ". Click a column to sort; click a bag for its plots and data quality.</p>"
            + table(header, trows, sortable=True, cls="fleet") + plot_div("fleet-overview")
            + "<h2>Flights</h2>" + "".join(sections))
    return page(title, body, [overview] + plots)


# ---------------------------------------------------------------------------------------------
# the paper report (kinetosis report OUTDIR)
# ---------------------------------------------------------------------------------------------
def markdown_html(md, figure_dir) -> str:
    """The subset of Markdown ``render_markdown`` writes (headings, paragraphs, lists, pipe
    tables, images) as HTML, PNG images embedded as data URIs from ``figure_dir``."""
    out, lines, i = [], md.splitlines(), 0
    while i < len(lines):
        line = lines[i]
        if line.startswith("|"):
            block = []
            while i < len(lines) and lines[i].startswith("|"):
                block.append([c.strip() for c in lines[i].strip().strip("|").split("|")])
                i += 1
            body = [r for r in block[1:] if not all(set(c) <= set("-: ") for c in r)]
            out.append(table([_inline(c) for c in block[0]], [[_inline(c) for c in r] for r in body]))
            continue
        image = re.fullmatch(r"!\[(.*?)\]\((.*?)\)", line.strip())
        if image:
            out.append(_embedded_image(Path(figure_dir) / image.group(2), image.group(1)))
        elif line.startswith("#"):
            level = len(line) - len(line.lstrip("#"))
            out.append(f"<h{level}>{_inline(line[level:].strip())}</h{level}>")
        elif line.startswith("- "):
            items = []
            while i < len(lines) and lines[i].startswith("- "):
                items.append(f"<li>{_inline(lines[i][2:])}</li>")
                i += 1
            out.append("<ul>" + "".join(items) + "</ul>")
            continue
        elif line.strip():
            out.append(f"<p>{_inline(line)}</p>")
        i += 1
    return "\n".join(out)


def _inline(text) -> str:
    return re.sub(r"`([^`]*)`", r"<code>\1</code>", esc(text))


def _embedded_image(path, alt) -> str:
    if not path.is_file():
        return f'<p class="bad">figure {esc(path.name)} missing</p>'
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return (f'<figure><img class="figure" alt="{esc(alt)}" '
            f'src="data:image/png;base64,{data}"><figcaption class="note">{esc(alt)}'
            "</figcaption></figure>")


def report_plots(doc):
    """Interactive versions of the study figures whose numbers report.json holds."""
    plots = []
    for axis, sweep in doc.get("sweeps", {}).items():
        plots.append({"id": f"sweep-{axis}", "title": f"Final FMSS over the {axis} DRB "
                      f"(Fig. {'6' if axis == 'pitch' else '12'})", "xlabel": f"{axis} DRB (rad/s)",
                      "xtype": "log", "ylabel": "FMSS after exposure",
                      "traces": [trace(f"{c['other_axis']} {c['other_drb_rad_s']:g} "
                                       f"({c['other_label']})", sweep["drb_rad_s"],
                                       c["fmss_final_mean"], mode="lines+markers")
                                 for c in sweep["curves"]]})
    rows = doc.get("sensitivity") or []
    if rows:
        order = np.argsort([r["lateral_rms_pct"] for r in rows])
        x = [rows[k]["lateral_rms_pct"] for k in order]
        names = list(rows[0]["reduction_pct"])
        plots.append({"id": "sensitivity", "title": "FMSS reduction vs ads33 over turbulence",
                      "xlabel": "lateral CETI rms (% travel)", "xtype": "log",
                      "ylabel": "reduction (%)",
                      "traces": [trace(n, x, [rows[k]["reduction_pct"][n] for k in order],
                                       mode="lines+markers") for n in names]})
    return plots


def report_page(doc, markdown, figure_dir) -> str:
    """report.html of ``kinetosis report``: report.md's tables and figures plus interactive
    plots of the DRB sweeps and the turbulence sensitivity."""
    plots = report_plots(doc)
    interactive = ("<h2>Interactive study plots</h2>" + "".join(plot_div(p["id"]) for p in plots)
                   if plots else "")
    md = re.sub(r"\A# .*\n", "", markdown)  # the page has its own title
    return page("kinetosis_ros report", interactive + markdown_html(md, figure_dir), plots,
                "The paper's numbers next to ours; figures as in report.md.")
