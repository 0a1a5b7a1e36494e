"""Command-line conventions shared by the commands."""

import argparse
from pathlib import Path

import pytest

from hybridgran.cli import build_parser, main
from hybridgran.cli.options import positive_int


@pytest.mark.parametrize("command", [["collapse", "--out", "o"], ["crosscheck", "--engine", "lammps", "--out", "o"]])
def test_set_takes_several_values_after_one_flag_or_the_flag_repeated(command):
    parser = build_parser()
    together = parser.parse_args([*command, "--set", "sph.t_end_s=0.1", "physics.dimension=2"])
    repeated = parser.parse_args([*command, "--set", "sph.t_end_s=0.1", "--set", "physics.dimension=2"])
    assert together.set == repeated.set == ["sph.t_end_s=0.1", "physics.dimension=2"]


COMMANDS = ["run", "calibrate", "postprocess", "collapse", "crosscheck", "report", "bench", "law"]


@pytest.mark.parametrize("command", COMMANDS)
def test_help_texts_carry_no_sphinx_markup(command, capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args([command, "--help"])
    text = capsys.readouterr().out
    assert "``" not in text and ":mod:" not in text and ":func:" not in text


SIMULATIONS = {"run", "calibrate", "collapse", "crosscheck", "bench", "validate"}  # the commands that run a simulation


def leaf_parsers(parser=None, name=()):
    """(command words, parser) of every command that runs, nested ones (law show|plot|export) included."""
    parser = parser or build_parser()
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        yield name, parser
        return
    for word, sub in subs[0].choices.items():
        yield from leaf_parsers(sub, (*name, word))


def options(parser):
    return {s: a for a in parser._actions for s in a.option_strings}


def test_every_command_follows_the_shared_conventions():
    seen = set()
    for words, parser in leaf_parsers():
        name = " ".join(words)
        seen.add(name)
        opts = options(parser)
        assert "--workers" not in opts and "--nprocs" not in opts, name
        if "--out" in opts:
            out = opts["--out"]
            assert out.metavar == "DIR" and out.default == Path(f"hybridgran_{words[0]}"), f"{name}: --out's rule"
        if parser.get_default("run_log"):
            assert "--out" in opts, f"{name} writes run.log into --out"
        if name != "law show":  # prints only what was asked for
            assert "--quiet" in opts, f"{name} has no --quiet"
        assert ("--dry-run" in opts) == (name in SIMULATIONS), f"{name}: --dry-run exactly where a simulation runs"
        assert ("--yes" in opts) == (name in SIMULATIONS), f"{name}: --yes exactly where a simulation runs"
        if "--np" in opts:
            np_ = opts["--np"]
            assert np_.dest == "np" and np_.type is positive_int and np_.default == 1 and "MPI ranks" in np_.help, name
        if "--jobs" in opts:
            assert opts["--jobs"].type is positive_int and "side by side" in opts["--jobs"].help, name
        if "--set" in opts:
            assert isinstance(opts["--set"], argparse._ExtendAction), name
    assert SIMULATIONS | {"postprocess", "report", "law show", "law plot", "law export"} == seen


def test_dry_run_prints_the_scene_and_its_particle_count_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "never"
    assert main(["collapse", "--out", str(out), "--dry-run", "--set", "sph.t_end_s=0.5"]) == 0
    text = capsys.readouterr().out
    assert "sph.t_end_s = 0.5" in text and "sph.spacing_m = 0.00123" in text
    assert "particles: 9360" in text  # the one-sided scene file's 65 x 48 x 3 lattice
    assert "estimates (rough" in text and not out.exists()
