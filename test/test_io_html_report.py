"""HTML reports as people open them: in a real (headless) browser.

``kinetosis score BAG --html``, ``kinetosis score DIR --recursive --html`` and ``kinetosis
report OUT`` pages are loaded in headless Chromium (test/browser.py, DevTools protocol): every
plot the page's data describe must exist in the DOM with its traces drawn as SVG after the
scripts ran, every embedded figure must have decoded, and a screenshot must not be blank.
The envelope that keeps long flights small is checked against the full series (every peak
kept).  Browser tests skip, saying so, when no Chromium is installed.

Set KINETOSIS_DOCS_SCREENSHOTS=DIR to keep the screenshots (docs/html/ holds one per page type).
"""
import json
import os
import re
import time
from pathlib import Path

import numpy as np
import pytest

from browser import Browser, find_browser, png_is_blank
from kinetosis_ros.cli.main import main
from kinetosis_ros.io.envelope import EnvelopeBuilder
from kinetosis_ros.io.synthetic import SineMotion, write_imu_bag

MOTION = SineMotion(pitch_amp_rad=0.08, pitch_freq_hz=0.2, heave_amp_mps2=1.0, heave_freq_hz=0.16)
NO_BROWSER = ("headless Chromium not found: install Debian's chromium (`apt-get install "
              "chromium`; .ci/run does when apt is available) or set KINETOSIS_CHROMIUM")


# ---------------------------------------------------------------------------------------------
# envelope
# ---------------------------------------------------------------------------------------------
def test_envelope_keeps_every_peak_and_stays_bounded():
    """A 3.6 M-sample series with two one-sample spikes: the envelope has <= 2 * 2 * bins
    points per column, its max/min are the series' own (value and time), time is ordered."""
    rng = np.random.default_rng(3)
    n = 3_600_000
    t = np.arange(n) / 100.0
    y = np.column_stack([np.sin(t / 50.0) + 0.01 * rng.standard_normal(n), np.cos(t / 70.0)])
    y[1_234_567, 0], y[2_222_221, 1] = 7.5, -6.25
    builder = EnvelopeBuilder(max_bins=1000)
    for start in range(0, n, 4999):  # chunk size unrelated to the bin width
        builder.push(t[start:start + 4999], y[start:start + 4999])
    env = builder.result()
    assert env.samples == n
    assert env.values.shape[1] <= 2 * 2 * 1000 + 2
    assert env.values.shape[1] >= 2 * 1000
    for c in range(2):
        assert env.values[c].max() == y[:, c].max() and env.values[c].min() == y[:, c].min()
        assert np.all(np.diff(env.t_s[c]) >= 0)
    assert env.t_s[0][np.argmax(env.values[0])] == t[1_234_567]
    assert env.t_s[1][np.argmin(env.values[1])] == t[2_222_221]


def test_short_series_envelope_is_the_series_itself():
    t = np.linspace(0, 10, 501)
    y = np.sin(t)
    builder = EnvelopeBuilder(max_bins=2000)
    builder.push(t[:200], y[:200])
    builder.push(t[200:], y[200:])
    env = builder.result()
    np.testing.assert_array_equal(env.t_s[0], t)
    np.testing.assert_array_equal(env.values[0], y)


def test_score_envelope_holds_the_true_fmss_max(tmp_path):
    """The scorer feeds every grid sample into the envelope: its max is the summary's max."""
    from kinetosis_ros.io.scoring import ScoreOptions, score_bag

    bag = tmp_path / "bag"
    write_imu_bag(bag, 120.0, 50.0, MOTION)
    result = score_bag(bag, ScoreOptions(display_bins=50, chunk_size=333))
    for m in ("nonlinear", "linear"):
        env = result.envelope[f"fmss/{m}"]
        assert env.samples == result.summary["grid_samples"]
        assert env.values.max() == result.summary["fmss_max"][m]
        assert env.values.shape[1] <= 2 * 2 * 50 + 2
        assert result.envelope[f"conflict/{m}"].values.shape[0] == 3


# ---------------------------------------------------------------------------------------------
# browser
# ---------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def browser():
    exe = find_browser()
    if exe is None:
        pytest.skip(NO_BROWSER)
    b = Browser(exe)
    yield b
    b.close()


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    root = tmp_path_factory.mktemp("fleet")
    write_imu_bag(root / "calm", 60.0, 50.0, SineMotion(pitch_amp_rad=0.02, pitch_freq_hz=0.2,
                                                          heave_amp_mps2=0.2, heave_freq_hz=0.16))
    write_imu_bag(root / "rough", 90.0, 50.0, MOTION)
    (root / "broken").mkdir()
    (root / "broken" / "junk.mcap").write_bytes(bytes(range(256)) * 4)
    return root


def page_data(path):
    text = Path(path).read_text(encoding="utf-8")
    block = re.search(r'<script type="application/json" id="kinetosis-data">(.*?)</script>',
                      text, re.S).group(1)
    return json.loads(block.replace("<\\/", "</"))


def assert_every_plot_rendered(browser, path, name):
    """Every plot of the page's data is a plotly graph with all its traces drawn, every image
    decoded, and the screenshot is not blank. Returns the load time (s)."""
    load_s = browser.open(path)
    browser.evaluate("window.kinetosisRenderAll()")
    specs = page_data(path)["plots"]
    assert specs, "the page describes no plots"
    drawn = browser.evaluate("""Object.fromEntries(Array.from(document.querySelectorAll('div.plot'))
        .map(d => [d.id, {svg: d.querySelectorAll('.main-svg').length,
                          traces: d.querySelectorAll('.scatterlayer .trace').length,
                          points: (d.data || []).reduce((n, t) => n + (t.x ? t.x.length : 0), 0)}]))""")
    for spec in specs:
        assert spec["id"] in drawn, f"{spec['id']}: no element"
        got = drawn[spec["id"]]
        assert got["svg"] > 0, f"{spec['id']}: plotly did not draw"
        assert got["traces"] == len(spec["traces"]), (spec["id"], got)
        assert got["points"] == sum(len(t["x"]) for t in spec["traces"]), (spec["id"], got)
    images = browser.evaluate("Array.from(document.images).map(i => i.complete && i.naturalWidth)")
    assert all(w and w > 0 for w in images), images
    png = browser.screenshot()
    blank, colours = png_is_blank(png)
    assert not blank, f"{name}: screenshot blank ({colours} colours)"
    keep = os.environ.get("KINETOSIS_DOCS_SCREENSHOTS")
    if keep:
        Path(keep).mkdir(parents=True, exist_ok=True)
        (Path(keep) / f"{name}.png").write_bytes(png)
    return load_s


def test_score_html_page_renders_every_plot(browser, bags, tmp_path, capsys):
    out = tmp_path / "flight.html"
    code = main(["score", str(bags / "rough"), "--html", str(out), "--json"])
    summary = json.loads(capsys.readouterr().out)
    assert code == 0 and summary["html"] == str(out)
    specs = {p["id"]: p for p in page_data(out)["plots"]}
    assert set(specs) == {"flight-fmss", "flight-conflict"}
    assert [t["name"] for t in specs["flight-fmss"]["traces"]] == ["nonlinear", "linear"]
    assert len(specs["flight-conflict"]["traces"]) == 6
    assert max(specs["flight-fmss"]["traces"][0]["y"]) == pytest.approx(
        summary["fmss_max"]["nonlinear"], rel=1e-5)
    assert assert_every_plot_rendered(browser, out, "score_flight") < 30
    text = browser.evaluate("document.body.innerText")
    assert f"{summary['fmss_final']['nonlinear']:.4g}" in text
    assert "Data quality" in text and "dropped samples" in text
    # zooming one time axis zooms the other
    browser.evaluate("Plotly.relayout(document.getElementById('flight-fmss'), "
                     "{'xaxis.range': [10, 20]}).then(() => null)")
    other = None
    for _ in range(100):
        other = browser.evaluate("document.getElementById('flight-conflict').layout.xaxis.range")
        if other == [10, 20]:
            break
        time.sleep(0.05)
    assert other == [10, 20]


def test_score_html_takes_extra_series_generically_cabin_seats(browser, bags, tmp_path, capsys):
    """A score result with further series (``--cabin``: FMSS per seat) gets a plot per group,
    one trace per seat, and its per-seat records as a table, without the page knowing seats."""
    cabin = Path(__file__).resolve().parents[1] / "config" / "cabin.yaml"
    out = tmp_path / "cabin.html"
    assert main(["score", str(bags / "rough"), "--cabin", str(cabin), "--html", str(out),
                 "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    seats = [s["name"] for s in summary["seats"]]
    specs = {p["id"]: p for p in page_data(out)["plots"]}
    assert list(specs)[:2] == ["flight-fmss", "flight-conflict"]
    for model in ("nonlinear", "linear"):
        spec = specs[f"flight-seats_{model}"]
        assert [t["name"] for t in spec["traces"]] == seats
        for trace, seat in zip(spec["traces"], summary["seats"]):
            assert max(trace["y"]) == pytest.approx(seat["fmss_max"][model], rel=1e-5)
    assert_every_plot_rendered(browser, out, "score_cabin")
    text = browser.evaluate("document.body.innerText")
    assert all(name in text for name in seats) and summary["worst_seat"] in text


def test_score_html_refuses_to_overwrite(bags, tmp_path, capsys):
    out = tmp_path / "exists.html"
    out.write_text("keep me")
    assert main(["score", str(bags / "calm"), "--html", str(out)]) == 2
    assert "exists" in capsys.readouterr().err and out.read_text() == "keep me"


def test_fleet_html_sortable_table_links_to_every_flight(browser, bags, tmp_path, capsys):
    out = tmp_path / "fleet.html"
    code = main(["score", str(bags), "--recursive", "--html", str(out), "--jobs", "1", "--json"])
    doc = json.loads(capsys.readouterr().out)
    assert code == 1 and doc["failed"] == 1 and doc["scored"] == 2  # the broken bag
    assert_every_plot_rendered(browser, out, "score_fleet")
    rows = browser.evaluate("Array.from(document.querySelectorAll('table.fleet tbody tr'))"
                            ".map(r => [r.cells[1].textContent, r.cells[4].dataset.value])")
    assert len(rows) == 3
    # sort by final nonlinear FMSS, descending (two clicks): rough, calm, then the failed bag
    browser.evaluate("const th = document.querySelectorAll('table.fleet th')[4]; th.click(); th.click();")
    order = browser.evaluate("Array.from(document.querySelectorAll('table.fleet tbody tr'))"
                             ".map(r => r.cells[1].textContent)")
    by_fmss = sorted((r for r in doc["bags"] if "error" not in r),
                     key=lambda r: -r["fmss_final"]["nonlinear"])
    assert order[:2] == [r["bag"] for r in by_fmss] and order[2].endswith("junk.mcap")
    # every link opens its flight's section; the failed one shows the reason
    links = browser.evaluate("Array.from(document.querySelectorAll('table.fleet a'))"
                             ".map(a => a.getAttribute('href'))")
    assert sorted(links) == ["#flight-0", "#flight-1", "#flight-2"]
    browser.open(out)
    browser.evaluate("document.querySelector('a[href=\"#flight-1\"]').click()")
    assert browser.evaluate("document.getElementById('flight-1').open") is True
    assert browser.evaluate("document.querySelectorAll('#flight-1 .main-svg').length") > 0
    bad = [i for i, r in enumerate(doc["bags"]) if "error" in r][0]
    assert "cannot read" in browser.evaluate(f"document.getElementById('flight-{bad}').textContent")


def test_report_html_embeds_every_figure_and_renders(browser, quick_report):
    out = quick_report
    page = out / "report.html"
    figures = json.loads((out / "report.json").read_text())["figures"]
    text = page.read_text(encoding="utf-8")
    body_html = text.split("<script")[0]  # the page's own markup, before data and plotly.js
    assert body_html.count('src="data:image/png;base64,') == len(figures)
    assert 'src="http' not in body_html and "<link" not in body_html
    assert_every_plot_rendered(browser, page, "report")
    body = browser.evaluate("document.body.innerText")
    assert "ads33" in body and "9.4" in body and "-28 %" in body
    assert browser.evaluate("document.images.length") == len(figures)


def test_ten_hour_flight_page_is_small_and_opens_fast(browser, bags, tmp_path):
    """A 10 h, 100 Hz flight (3.6 M samples per series, a one-sample FMSS spike in hour 7):
    the page stays under 6 MB (plotly.js is 4.8 MB of it), keeps the spike, opens < 5 s and
    not much slower than the page of a 90 s flight in the same browser (best of two each)."""
    from kinetosis_ros.io.html_report import flight_page, plotly_js
    from kinetosis_ros.io.scoring import ScoreResult

    n, chunk = 3_600_000, 5000
    t = np.arange(n) / 100.0
    fmss = 5.0 * (1 - np.exp(-t / 3600.0))
    fmss[7 * 360_000 + 17] = 19.5
    conflict = 0.1 * np.column_stack([np.sin(t / 3), np.cos(t / 5), np.sin(t / 7)])
    envelope = {}
    for key, values in (("fmss/nonlinear", fmss), ("conflict/nonlinear", conflict)):
        b = EnvelopeBuilder()
        for s in range(0, n, chunk):
            b.push(t[s:s + chunk], values[s:s + chunk])
        envelope[key] = b.result()
    q = {"samples": n, "rate_hz": 100.0, "median_rate_hz": 100.0, "gaps": 0, "longest_gap_s": 0.0,
         "dropped_samples": 0, "nonfinite_samples": 0, "truncated": False, "notes": []}
    summary = {"bag": "ten_hours", "topic": "/imu", "samples": n, "duration_s": t[-1],
               "models": ["nonlinear"], "fmss_final": {"nonlinear": fmss[-1]},
               "fmss_max": {"nonlinear": 19.5}, "conflict_final": {"nonlinear": conflict[-1]},
               "conflict_rms": {"nonlinear": [0.07, 0.07, 0.07]}, "msdv_z": 1.0, "vi_pct": 0.3,
               "quality": q}
    path = tmp_path / "ten_hours.html"
    path.write_text(flight_page(ScoreResult(summary, {}, envelope)), encoding="utf-8")
    size = path.stat().st_size
    assert size < 6e6 and size - len(plotly_js()) < 1e6, size
    spec = page_data(path)["plots"][0]
    assert max(spec["traces"][0]["y"]) == 19.5
    short = tmp_path / "short.html"
    assert main(["score", str(bags / "rough"), "--html", str(short)]) == 0
    load_s = min(assert_every_plot_rendered(browser, path, "ten_hours") for _ in range(2))
    short_s = min(browser.open(short) for _ in range(2))
    assert load_s < 5.0, f"10 h page took {load_s:.2f} s to open"
    assert load_s < 2.0 * short_s + 0.5, (load_s, short_s)
