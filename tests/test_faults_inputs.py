"""Inputs that ended in a traceback or an unbounded message: a scenario nested 10,000 deep is one
line, exit 2, in every command that reads one; a 50 MB string is refused in a line of bounded
length; whatever a message echoes of the input is cut."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import pytest

from ahv_codegen.cli import campaign, margin, sim
from ahv_codegen.cli import fmu as fmu_cli
from ahv_codegen.core.errors import MAX_LINE, InputError, report

DEPTH = 10_000
#: Each command that reads a scenario, with the arguments that make it read one.
COMMANDS: dict[str, tuple[Callable[[list[str]], int], list[str]]] = {
    "sim": (sim.main, []),
    "campaign": (campaign.main, ["--corners"]),
    "margin": (margin.main, ["--controller", "dsc"]),
    "fmu": (fmu_cli.main, ["--fmus", "plant"]),
}
NESTED = {"tables": "reference = " + "{a = " * DEPTH + "1" + "}" * DEPTH + "\n",
          "arrays": "t_final = " + "[" * DEPTH + "1" + "]" * DEPTH + "\n"}


def run(command: str, scenario: Path, out: Path, capsys: pytest.CaptureFixture) -> tuple[int, str]:
    main, args = COMMANDS[command]
    code = main([*args, "--scenario", str(scenario), "--out", str(out)])
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err[:2000]
    assert not out.exists() or not any(out.iterdir())
    return code, lines[0]


@pytest.mark.parametrize("nesting", list(NESTED))
@pytest.mark.parametrize("command", list(COMMANDS))
def test_a_scenario_nested_10000_deep_is_one_line_exit_2(tmp_path: Path, capsys, command: str,
                                                        nesting: str) -> None:
    scenario = tmp_path / "deep.toml"
    scenario.write_text(NESTED[nesting])
    code, line = run(command, scenario, tmp_path / "out", capsys)
    assert code == 2 and f"{scenario}: nesting deeper than the schema allows" in line, line


def test_a_campaign_file_nested_10000_deep_is_one_line_exit_2(tmp_path: Path, capsys) -> None:
    spec = tmp_path / "campaign.toml"
    spec.write_text("corners = true\n" + NESTED["tables"].replace("reference", "scenario"))
    assert campaign.main(["--campaign", str(spec), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"error: --campaign {spec}: nesting deeper than the schema allows (tables of "
                   "keys, lists of numbers)"], err


@pytest.mark.parametrize("command", list(COMMANDS))
def test_a_50_mb_name_is_refused_in_a_short_line(tmp_path: Path, capsys, command: str) -> None:
    scenario = tmp_path / "long.toml"
    scenario.write_text('name = "' + "x" * 50_000_000 + '"\n')
    code, line = run(command, scenario, tmp_path / "out", capsys)
    assert code == 2 and "name: got a string of 50000000 characters" in line, line[:300]
    assert len(line) < 300


@pytest.mark.parametrize("text, what", [
    ('controller = "' + "y" * 250 + '"\n', "controller: got 'yyy"),
    ("[reference]\n" + "k" * 1_000_000 + " = 1\n", "reference.kkk"),
    ("t_final = [" + "1.0, " * 200_000 + "]\n", "t_final: got list [1.0, 1.0"),
    ('t_final = "' + "z" * 200 + '"\n', "t_final: got str 'zzz"),
], ids=["choice", "key", "list", "string-for-a-number"])
def test_what_a_message_echoes_of_the_input_is_cut(tmp_path: Path, capsys, text: str,
                                                   what: str) -> None:
    scenario = tmp_path / "echo.toml"
    scenario.write_text(text)
    code, line = run("sim", scenario, tmp_path / "out", capsys)
    assert code == 2 and what in line and len(line) < 250, line[:500]


def test_a_names_length_up_to_the_bound_is_taken(tmp_path: Path) -> None:
    from ahv_codegen.core import scenario as scenarios

    scenario = tmp_path / "named.toml"
    scenario.write_text(f'name = "{"n" * scenarios.MAX_STRING}"\n')
    assert scenarios.load(str(scenario))["name"] == "n" * scenarios.MAX_STRING
    scenario.write_text(f'name = "{"n" * (scenarios.MAX_STRING + 1)}"\n')
    with pytest.raises(scenarios.ScenarioError):
        scenarios.load(str(scenario))


def test_the_one_line_of_any_error_is_bounded(capsys) -> None:
    assert report(InputError("x" * 1_000_000 + "\nsecond line"), "prog") == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and len(err) <= len("prog: error: ") + MAX_LINE + 1
