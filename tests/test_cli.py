"""Command-line conventions shared by the commands."""

import pytest

from hybridgran.cli import build_parser


@pytest.mark.parametrize("command", [["collapse", "--out", "o"], ["crosscheck", "--engine", "lammps", "--out", "o"]])
def test_set_takes_several_values_after_one_flag_or_the_flag_repeated(command):
    parser = build_parser()
    together = parser.parse_args([*command, "--set", "sph.t_end_s=0.1", "physics.dimension=2"])
    repeated = parser.parse_args([*command, "--set", "sph.t_end_s=0.1", "--set", "physics.dimension=2"])
    assert together.set == repeated.set == ["sph.t_end_s=0.1", "physics.dimension=2"]


@pytest.mark.parametrize("command", ["run", "calibrate", "postprocess", "collapse", "crosscheck", "report", "bench"])
def test_help_texts_carry_no_sphinx_markup(command, capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args([command, "--help"])
    text = capsys.readouterr().out
    assert "``" not in text and ":mod:" not in text and ":func:" not in text
