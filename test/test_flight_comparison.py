"""The study options have one set of rules (flight.study.check_study_options): the synthesis
problem and the study commands apply the same ones, and the CLI names its own options in the
message (exit 2).  The comparison of the presets (flight.comparison) is what the commands and
the report present."""
import pytest

from kinetosis_ros.cli.main import main
from kinetosis_ros.errors import InputError
from kinetosis_ros.flight import comparison
from kinetosis_ros.flight.design import design_preset
from kinetosis_ros.flight.study import StudyOptionError, check_study_options
from kinetosis_ros.flight.synthesis import SynthesisProblem

BAD = [  # (flight keyword arguments, field, CLI arguments, CLI message)
    ({"seeds": 0}, "seeds", ["--seeds", "0"], "--seeds must be at least 1"),
    ({"duration_s": -5.0}, "duration_s", ["--duration", "-5"], "--duration must be positive"),
    ({"dt_s": float("nan")}, "dt_s", ["--dt", "nan"], "--dt must be positive"),
    ({"dt_s": 20.0, "duration_s": 10.0}, "dt_s", ["--dt", "20", "--duration", "10"],
     "--dt must not exceed --duration"),
]


@pytest.mark.parametrize("kwargs, field, argv, message", BAD)
def test_synthesis_problem_and_study_commands_apply_the_same_rules(kwargs, field, argv, message,
                                                                   capsys):
    with pytest.raises(StudyOptionError) as rules:
        check_study_options(**kwargs)
    with pytest.raises(StudyOptionError) as problem:
        SynthesisProblem(**kwargs)
    assert rules.value.field == problem.value.field == field
    assert str(rules.value) == str(problem.value)
    assert isinstance(problem.value, InputError)              # exit 2 wherever it surfaces
    for command in ("study", "drb-sweep", "synthesize"):
        assert main([command, *argv]) == 2, command
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err, (command, err)


def test_the_flight_message_names_the_fields():
    with pytest.raises(StudyOptionError, match="dt_s must not exceed duration_s"):
        check_study_options(dt_s=2.0, duration_s=1.0)
    with pytest.raises(StudyOptionError, match="turbulence must be one of light, medium, heavy"):
        check_study_options(turbulence="storm")
    with pytest.raises(StudyOptionError, match="scale must be positive"):
        check_study_options(scale=0.0)
    check_study_options()                                     # the defaults are valid


def test_design_document_reports_the_preset_and_every_axis():
    doc = comparison.design_document(design_preset("new"))
    assert doc["preset"] == "new" and doc["all_ads33_pass"] is True
    assert set(doc["plant"]["states"]) >= {"u", "v", "w", "p", "q", "r"}
    for axis in ("roll", "pitch", "yaw", "heave"):
        assert doc[axis]["ads33"]["all"], axis


def test_study_document_ranks_the_presets_and_pairs_the_seeds():
    _, run, summary, reductions, ceti = comparison.run_presets(seeds=2, duration_s=60.0)
    doc = comparison.study_document(run, summary, reductions, ceti)
    assert doc["seeds"] == [0, 1] and doc["duration_s"] == 60.0
    assert set(doc["reduction_pct_paired"]) == {"new", "aggressive"}
    base = doc["presets"]["ads33"]["fmss_final_mean"]
    for name, value in doc["reduction_pct"].items():
        assert value == pytest.approx(100 * (1 - doc["presets"][name]["fmss_final_mean"] / base))
    assert doc["ranking_ok"] == (base > doc["presets"]["new"]["fmss_final_mean"]
                                 > doc["presets"]["aggressive"]["fmss_final_mean"])
