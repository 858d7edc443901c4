"""Every command's output reads right: numbers to significant digits that fit their size in text,
typed numbers in ``--json``, an example and every default in ``--help``.

The text checks run the commands a new user runs first (score of the demo bag, design, a short
study, linearize, msdv and bos-bles on the shipped example CSV) and fail on a float printed with
more than 6 significant digits or on an FMSS that rounds to ``0.00``; the JSON checks walk every
document and fail on a string that parses as a number.
"""
import argparse
import ast
import io
import json
import math
import re
from pathlib import Path

import pytest

import numpy as np

from kinetosis_ros.cli import output
from kinetosis_ros.cli.output import emit_json, json_text, plural, sig
from kinetosis_ros.cli.main import build_parser, main

ROOT = Path(__file__).resolve().parents[1]
DEMO_BAG = ROOT / "bags" / "graph_new_seed1_lockstep_60s"
EXAMPLE_CSV = ROOT / "examples" / "heave_0.2hz_1ms2_10min.csv"

TEXT_COMMANDS = {
    "score": ["score", str(DEMO_BAG)],
    "design": ["design"],
    "study": ["study", "--seeds", "1", "--duration", "30"],
    "linearize": ["linearize"],
    "msdv": ["msdv", str(EXAMPLE_CSV)],
    "bos-bles": ["bos-bles", str(EXAMPLE_CSV)],
}
FLOAT = re.compile(r"(?<![\w.])[-+]?(\d+\.\d+|\.\d+)(?:[eE][-+]?\d+)?(?![\w.])")
STRING_FIELDS = {"bag", "topic", "csv", "path", "plot", "out", "version", "hardware_id", "input"}
"""JSON keys whose values are text even when they look like a number (names, paths)."""


def run(capsys, argv):
    code = main(argv)
    out = capsys.readouterr()
    assert code in (0, 1), out.err
    return out.out


def significant_digits(token):
    mantissa = re.split(r"[eE]", token.lstrip("+-"))[0]
    digits = mantissa.replace(".", "").lstrip("0")
    return len(digits)


def long_floats(text):
    return [m.group(0) for m in FLOAT.finditer(text) if significant_digits(m.group(0)) > 6]


def numeric_strings(doc, path="$"):
    """(path, value) of every string in ``doc`` that parses as a number, outside STRING_FIELDS."""
    found = []
    if isinstance(doc, dict):
        for key, value in doc.items():
            if key not in STRING_FIELDS:
                found += numeric_strings(value, f"{path}.{key}")
    elif isinstance(doc, list):
        for i, value in enumerate(doc):
            found += numeric_strings(value, f"{path}[{i}]")
    elif isinstance(doc, str):
        try:
            float(doc)
        except ValueError:
            return found
        found.append((path, doc))
    return found


@pytest.mark.parametrize("value, text", [
    (0.00155237, "0.00155"), (0.00197, "0.00197"), (24.507306714674172, "24.5"),
    (0.4948600701420148, "0.495"), (0.2, "0.200"), (0.09996, "0.100"), (99.96, "100"),
    (1234.7, "1235"), (-0.3, "-0.300"), (1.5e-6, "1.50e-06"), (0.0, "0.00"),
    (float("nan"), "n/a"), (None, "n/a")])
def test_sig_keeps_three_significant_digits(value, text):
    assert sig(value) == text


def test_plural():
    assert plural(1, "bag") == "1 bag" and plural(2, "bag") == "2 bags"


def test_json_has_numpy_values_converted_and_nan_as_null():
    """numpy NaN scalars too (np.float64 is a float: it used to pass through as NaN and make
    emit_json raise, allow_nan=False)."""
    buf = io.StringIO()
    doc = {"a": np.arange(3), "b": np.float64(np.nan), "c": (np.int64(2), float("inf")),
           "d": {1: np.float32(0.5)}, "e": np.float32(np.inf)}
    emit_json(doc, buf)
    assert json.loads(buf.getvalue()) == {"a": [0, 1, 2], "b": None, "c": [2, None],
                                          "d": {"1": 0.5}, "e": None}
    assert json_text(doc) == buf.getvalue()


CLI_DIR = ROOT / "kinetosis_ros" / "cli"
OUTPUT_ONLY = {"json.dump", "json.dumps", "tqdm"}
"""Calls that belong to cli/output.py only: every other command module uses its helpers."""


def test_every_command_uses_the_one_output_module():
    offenders = []
    for path in sorted(CLI_DIR.glob("*.py")):
        if path.name == "output.py":
            continue
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.Call):
                name = ast.unparse(node.func)
                if name in OUTPUT_ONLY or name.endswith(".tqdm"):
                    offenders.append(f"{path.name}:{node.lineno} {name}")
            if isinstance(node, ast.ImportFrom) and node.module and "tqdm" in node.module:
                offenders.append(f"{path.name}:{node.lineno} from {node.module}")
    assert not offenders, offenders
    assert not (CLI_DIR / "common.py").exists()
    for name in ("emit_json", "sig", "plural", "wrote", "report_written", "progress"):
        assert callable(getattr(output, name))


def test_the_checks_catch_what_they_are_for():
    """The detectors themselves: a raw float and a numeric string are found."""
    assert long_floats("reduction 0.4948600701420148 and 24.5 %") == ["0.4948600701420148"]
    assert numeric_strings({"values": {"rate_hz": "100", "input": "imu"}}) == [
        ("$.values.rate_hz", "100")]


@pytest.mark.parametrize("command", sorted(TEXT_COMMANDS))
def test_text_output_has_no_unformatted_float(command, capsys):
    text = run(capsys, TEXT_COMMANDS[command])
    assert text.strip()
    assert long_floats(text) == [], text
    assert not re.search(r"\{'|': ", text), f"a Python dict in the text output:\n{text}"


@pytest.mark.parametrize("command", sorted(TEXT_COMMANDS))
def test_json_output_has_numbers_as_numbers(command, capsys):
    doc = json.loads(run(capsys, TEXT_COMMANDS[command] + ["--json"]))
    assert numeric_strings(doc) == []


def test_score_prints_fmss_to_three_significant_digits(capsys):
    """The demo bag's FMSS are ~0.0016 / 0.0020: the table must tell them apart, not print
    '0.002' for both (or '0.00')."""
    doc = json.loads(run(capsys, ["score", str(DEMO_BAG), "--json"]))
    text = run(capsys, ["score", str(DEMO_BAG)])
    for model, value in doc["fmss_final"].items():
        assert value > 0
        row = next(line for line in text.splitlines() if f" {model} " in line)
        cells = [c.strip() for c in row.split("│") if c.strip()]
        final = cells[2]
        assert final == sig(value), (row, value)
        assert math.isclose(float(final), value, rel_tol=5e-3)


def test_score_recursive_says_one_bag(capsys):
    text = run(capsys, ["score", str(DEMO_BAG.parent), "--recursive"])
    assert re.search(r"kinetosis score: \d+ bags?\b", text)
    count = int(re.search(r"kinetosis score: (\d+) bag", text).group(1))
    assert ("1 bag" in text and "1 bags" not in text) if count == 1 else f"{count} bags" in text


def test_score_lists_what_it_wrote_and_force_replaces(tmp_path, capsys):
    out, plot = tmp_path / "scored.csv", tmp_path / "score.png"
    doc = json.loads(run(capsys, ["score", str(DEMO_BAG), "--out", str(out), "--plot", str(plot),
                                  "--json"]))
    assert doc["written"] == [str(out), str(plot)] and out.stat().st_size and plot.stat().st_size
    assert main(["score", str(DEMO_BAG), "--out", str(out)]) == 2
    assert "--force" in capsys.readouterr().err
    out.write_text("old")
    assert main(["score", str(DEMO_BAG), "--out", str(out), "--force"]) == 0
    assert f"kinetosis score: wrote {out}" in capsys.readouterr().err
    assert out.read_text() != "old" and out.stat().st_size > 1000


def test_graph_diagnostics_are_typed():
    """graph --json reads the recorded /diagnostics through typed_diagnostic_values: the
    estimator's rate is a number, not "100"."""
    from kinetosis_ros.cli.graph import read_bag_summary
    from kinetosis_ros.io.ros_messages import typed_diagnostic_value

    info = read_bag_summary(DEMO_BAG)
    values = info["diagnostics"]["kinetosis_estimator: input"]["values"]
    assert isinstance(values["rate_hz"], (int, float)) and values["rate_hz"] > 0
    assert isinstance(values["gaps"], int)
    assert numeric_strings(info["diagnostics"]) == []
    assert typed_diagnostic_value("ok", "true") is True
    assert typed_diagnostic_value("fmss", "nan") != typed_diagnostic_value("fmss", "nan")
    assert typed_diagnostic_value("worst_seat", "12") == "12"
    assert typed_diagnostic_value("input", "imu") == "imu"


def _parsers(parser, name="kinetosis"):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub_name, sub in action.choices.items():
                yield from _parsers(sub, f"{name} {sub_name}")
    yield name, parser


def test_every_help_has_an_example_and_shows_every_default():
    parsers = list(_parsers(build_parser()))
    assert len(parsers) > 15
    for name, parser in parsers:
        text = parser.format_help()
        example = re.compile(r"examples?:\s+kinetosis ")
        assert parser.epilog and example.search(parser.epilog), name
        assert example.search(text), name
        assert "%%" not in text and "%(" not in text, name
        for action in parser._actions:
            assert action.help is not None, (name, action.dest)
            if action.help is argparse.SUPPRESS or not action.option_strings:
                continue
            if not any(action.default is v for v in (None, False, True, argparse.SUPPRESS)):
                assert "default" in action.help, (name, action.option_strings)


@pytest.mark.parametrize("argv", [["design"], ["linearize"]])
def test_commands_list_the_files_they_wrote(argv, tmp_path, capsys):
    """Text: 'kinetosis CMD: wrote FILE' on stderr at the end; --json: a "written" list."""
    plot = tmp_path / "a.png"
    assert main(argv + ["--plot", str(plot)]) == 0
    assert f"kinetosis {argv[0]}: wrote {plot}" in capsys.readouterr().err
    assert plot.stat().st_size > 0
    plot.unlink()
    assert main(argv + ["--plot", str(plot), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["written"] == [str(plot)]


def test_score_reports_progress_over_the_bags_messages():
    """score's progress bar is fed by score_bag: every message counted once, against the
    bag's index."""
    from kinetosis_ros.io.scoring import ScoreOptions, score_bag

    calls = []
    score_bag(DEMO_BAG, ScoreOptions(chunk_size=1000, models=("nonlinear",)),
              progress=lambda n, total: calls.append((n, total)))
    total = calls[0][1]
    assert len(calls) > 3 and total > 1000
    assert sum(n for n, _ in calls) == total and all(t == total for _, t in calls)


@pytest.mark.parametrize("how", ["cause", "context"])
def test_an_interrupt_that_surfaces_as_another_error_exits_130_and_says_both(
        how, monkeypatch, capsys):
    """Ctrl-C inside C code (rclpy, numba) can come back as that code's own error, and a
    cleanup that fails while the interrupt unwinds replaces it: still an interrupted run (130,
    as a plain Ctrl-C), not an "internal error" (3), and the second error is said."""
    from kinetosis_ros.cli import score

    def interrupted(args):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as exc:
            if how == "cause":
                raise RuntimeError("wait set failed") from exc
            raise ProcessLookupError("no such process group")

    monkeypatch.setattr(score, "run", interrupted)
    assert main(["score", "bags/graph_new_seed1_lockstep_60s"]) == 130
    err = capsys.readouterr().err
    assert "interrupted" in err and "internal error" not in err
    assert ("wait set failed" if how == "cause" else "no such process group") in err


def test_a_plain_bug_is_still_an_internal_error(monkeypatch, capsys):
    from kinetosis_ros.cli import score

    monkeypatch.setattr(score, "run", lambda args: 1 / 0)
    assert main(["score", "bags/graph_new_seed1_lockstep_60s"]) == 3
    assert "internal error: ZeroDivisionError" in capsys.readouterr().err


def _command_that(body):
    """``kinetosis score`` whose work is ``body()``, for the exit-code tests."""
    import kinetosis_ros.cli.main as cli_main

    real = cli_main.build_parser

    def build(command=None):
        parser = real(command)
        parse = parser.parse_args

        def parse_args(argv=None):
            args = parse(argv)
            args.func = lambda args: body()
            return args
        parser.parse_args = parse_args
        return parser
    return build


def _ctrl_c_reported_as_another_error():
    import signal

    try:
        signal.raise_signal(signal.SIGINT)   # Ctrl-C, inside C code that reports it as...
    except KeyboardInterrupt:
        pass
    # ...its own error, with no link to the interrupt (pybind11, in `kinetosis graph`, CI)
    raise RuntimeError("Unable to convert call argument '0' to Python object")


def test_a_ctrl_c_that_comes_back_as_another_error_still_exits_130(monkeypatch, capsys):
    import signal

    import kinetosis_ros.cli.main as cli_main

    before = signal.getsignal(signal.SIGINT)
    monkeypatch.setattr(cli_main, "build_parser", _command_that(_ctrl_c_reported_as_another_error))
    assert main(["score", "x"]) == 130
    err = capsys.readouterr().err
    assert "interrupted (and then RuntimeError: Unable to convert" in err, err
    assert "internal error" not in err
    assert signal.getsignal(signal.SIGINT) is before          # put back


def test_the_same_error_without_a_ctrl_c_is_an_internal_error(monkeypatch, capsys):
    import kinetosis_ros.cli.main as cli_main

    def broken():
        raise RuntimeError("Unable to convert call argument '0' to Python object")
    monkeypatch.setattr(cli_main, "build_parser", _command_that(broken))
    assert main(["score", "x"]) == cli_main.INTERNAL_ERROR
    assert "internal error: RuntimeError" in capsys.readouterr().err
