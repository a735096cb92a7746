"""The command line: outputs, and one-line errors with exit code 2."""

import argparse
import os
import re
import subprocess
import sys

import numpy as np
import pytest

from drake_formation import __version__, cli
from drake_formation.cli import parser as parser_module

SMALL = ["--set", "robots.count=4", "--set", "robots.mass=1.0", "--set", "duration=0.2"]


def _run(capsys, *argv):
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("choice", [["paper_sync"], ["--scenario", "paper_sync"]])
def test_simulate_bundled_scenario_writes_npz_and_summary(capsys, tmp_path, choice):
    path = tmp_path / "run.npz"
    code, out, err = _run(capsys, "simulate", *choice, *SMALL, "--output", str(path))
    assert code == 0, err
    assert "position error (m)" in out and "sync error" in out
    with np.load(path) as data:
        for key in (
            "t",
            "q",
            "v",
            "theta",
            "omega",
            "q_desired",
            "position_error",
            "sync_error",
            "force",
            "heading_torque",
            "mass_estimate",
            "active",
            "lyapunov",
            "scenario",
        ):
            assert key in data.files, key
        assert data["q"].shape == (41, 4, 2)
        assert "robots:" in str(data["scenario"])
    assert "0.20 / 0.2 s simulated" in err  # progress on stderr


def test_simulate_a_file_with_overrides(capsys, tmp_path):
    scenario = tmp_path / "mine.yaml"
    scenario.write_text(
        "mine:\n  duration: 0.1\n  robots: {count: 4, mass: 2.0}\n"
        "  controller: {beta: 0.0, K_eps: 0.0}\n"
    )
    path = tmp_path / "out.npz"
    code, _, err = _run(
        capsys,
        "simulate",
        str(scenario),
        "--set",
        "controller.Lambda=20",
        "--output",
        str(path),
        "--quiet",
    )
    assert code == 0, err
    assert err == ""
    with np.load(path) as data:
        assert "Lambda: 20.0" in str(data["scenario"])


TWO = (
    "a:\n  description: the first\n  duration: 0.05\n  robots: {count: 4, mass: 1.0}\n"
    "bee:\n  duration: 0.1\n  robots: {count: 4, mass: 1.0}\n"
)


@pytest.fixture
def two(tmp_path):
    """A YAML file of two scenarios, ``a`` (described) and ``bee``."""
    path = tmp_path / "two.yaml"
    path.write_text(TWO)
    return path


def test_simulate_picks_one_scenario_of_a_file(capsys, tmp_path, two):
    path = tmp_path / "bee.npz"
    code, _, err = _run(
        capsys, "simulate", str(two), "--scenario", "bee", "--output", str(path)
    )
    assert code == 0, err
    assert err.startswith("bee: ")  # progress names the scenario
    with np.load(path) as data:
        assert data["t"][-1] == pytest.approx(0.1)  # bee's duration, not a's


@pytest.mark.parametrize(
    ("argv", "names"),
    [
        (["simulate", "{two}"], "(a, bee)"),
        (["montecarlo", "{two}", "--samples", "1", "--output-dir", "{dir}"], "a, bee"),
    ],
)
def test_several_scenarios_without_a_choice_exit_2_naming_them(
    capsys, tmp_path, two, argv, names
):
    argv = [a.format(two=two, dir=tmp_path / "study") for a in argv]
    code, out, err = _run(capsys, *argv)
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1, err
    assert err.startswith(f"drake-formation: error: {argv[0]} needs one scenario")
    assert names in err and "--scenario NAME" in err
    assert sorted(os.listdir(tmp_path)) == ["two.yaml"]


def test_version(capsys):
    with pytest.raises(SystemExit) as caught:
        cli.main(["--version"])
    assert caught.value.code == 0
    assert capsys.readouterr().out == f"drake-formation {__version__}\n"


def test_list_bundled_with_aligned_descriptions(capsys):
    code, out, _ = _run(capsys, "list")
    assert code == 0
    lines = dict(line.split(maxsplit=1) for line in out.splitlines())
    assert {"paper_sync", "paper_nonsync"} <= set(lines)
    assert lines["paper_sync"].startswith("Section IV, Fig. 5: 20 point masses")
    columns = {line.index(lines[line.split()[0]]) for line in out.splitlines()}
    assert columns == {len("paper_triangle_nonsync") + 2}


def test_list_a_file_prints_a_bare_name_without_description(capsys, two):
    code, out, _ = _run(capsys, "list", str(two))
    assert code == 0
    assert out.splitlines() == ["a    the first", "bee"]


def test_every_command_has_a_function():
    parser = parser_module.make_parser()
    (commands,) = [
        a for a in parser._actions if isinstance(a, argparse._SubParsersAction)
    ]
    assert set(commands.choices) == set(cli.COMMANDS)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--scenario", "nope"], "unknown scenario 'nope'"),
        (
            ["--scenario", "paper_sync", "--set", "controller.betta=1"],
            "controller.betta",
        ),
        (
            ["--scenario", "paper_sync", "--set", "controller.beta=fast"],
            "controller.beta",
        ),
        (["--scenario", "paper_sync", "--set", "robots.mass=[1, 2]"], "robots.mass"),
        (["--scenario", "paper_sync", "--set", "robots.mass=-1"], "robots.mass"),
        (["--scenario", "paper_sync", "--set", "controller.K_r=-5"], "controller.K_r"),
        (
            ["--scenario", "paper_sync", "--set", "controller.period=0"],
            "controller.period must be > 0, got 0",
        ),
        (
            [
                "--scenario",
                "paper_sync",
                "--set",
                "formation.phase_deg=[0]",
                "--set",
                "robots.count=3",
                "--set",
                "robots.mass=1",
            ],
            "phase_deg",
        ),
        (
            [
                "--scenario",
                "paper_sync",
                "--set",
                "robots.count=4",
                "--set",
                "robots.mass=1",
                "--set",
                "formation.phase_deg=[0, 100, 200, 300]",
            ],
            "curve_frame",
        ),
        (["/no/such/file.yaml"], "/no/such/file.yaml"),
        (
            ["--scenario", "paper_sync", "--output", "/no/such/dir/run.npz"],
            "/no/such/dir",
        ),
        (["--scenario", "paper_sync", "--set", "duration"], "duration"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(capsys, tmp_path, argv, message):
    os.chdir(tmp_path)
    code, _, err = _run(capsys, "simulate", *argv)
    assert code == 2
    assert message in err
    assert len(err.strip().splitlines()) == 1, err
    assert "Traceback" not in err
    assert list(tmp_path.iterdir()) == []  # nothing written


def test_unknown_option_is_one_line_and_exit_2(capsys):
    with pytest.raises(SystemExit) as caught:
        cli.main(["simulate", "--bogus"])
    err = capsys.readouterr().err
    assert caught.value.code == 2
    assert err.strip() == "drake-formation: error: unrecognized arguments: --bogus"


def test_console_script_exits_2_without_traceback(tmp_path):
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "drake_formation.cli",
            "simulate",
            "--scenario",
            "paper_sync",
            "--set",
            "controller.mode=fast",
        ],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        check=False,
    )
    assert proc.returncode == 2
    assert proc.stderr.startswith("drake-formation: error: controller.mode")
    assert "Traceback" not in proc.stderr


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    """A short result file written by `simulate`."""
    run = tmp_path_factory.mktemp("small") / "run.npz"
    argv = ["simulate", "paper_sync", *SMALL, "--output", str(run), "--quiet"]
    assert cli.main(argv) == 0
    return run


def test_animate_writes_html_and_gif_next_to_the_run(capsys, tmp_path, small_run):
    run = tmp_path / "run.npz"
    run.write_bytes(small_run.read_bytes())
    code, out, err = _run(capsys, "animate", str(run), "--fps", "10")
    assert code == 0, err
    assert (tmp_path / "run.html").stat().st_size > 100_000
    assert (tmp_path / "run.gif").read_bytes()[:4] == b"GIF8"
    assert "run.html" in out and "run.gif" in out


def test_animate_output_dir_and_explicit_file(capsys, tmp_path, small_run):
    code, out, err = _run(
        capsys,
        "animate",
        str(small_run),
        "--fps",
        "5",
        "--output-dir",
        str(tmp_path / "new"),
        "--html",
        str(tmp_path / "page.html"),
    )
    assert code == 0, err
    assert os.listdir(tmp_path / "new") == ["run.gif"]
    assert "page.html" in out
    assert (tmp_path / "page.html").is_file()
    assert sorted(os.listdir(small_run.parent)) == ["run.npz"]


def test_animate_with_nothing_to_write_exits_2(capsys, small_run):
    code, out, err = _run(capsys, "animate", str(small_run), "--no-html", "--no-gif")
    assert code == 2 and out == ""
    assert err == (
        "drake-formation: error: nothing to write: --no-html and --no-gif both given\n"
    )


def _output_argv(command, run, output):
    """A quick `command` writing into the folder ``output``."""
    return {
        "diagram": ["diagram", "paper_sync", "--output-dir", output],
        "figures": ["figures", "--only", "table", "--output-dir", output],
        "animate": ["animate", str(run), "--output-dir", output],
        "montecarlo": [
            *["montecarlo", "paper_sync", "--samples", "1"],
            *["--output-dir", output],
        ],
    }[command]


@pytest.mark.parametrize("command", ["diagram", "figures", "animate", "montecarlo"])
@pytest.mark.parametrize(
    ("where", "message"),
    [
        ("missing/deeper", "--output-dir's parent folder does not exist: "),
        ("a_file", "--output-dir is not a folder: "),
    ],
)
def test_bad_output_dir_is_one_line_and_exit_2(
    capsys, tmp_path, small_run, command, where, message
):
    (tmp_path / "a_file").write_text("")
    argv = _output_argv(command, small_run, str(tmp_path / where))
    code, out, err = _run(capsys, *argv)
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1, err
    assert message in err and str(tmp_path) in err, err
    assert sorted(os.listdir(tmp_path)) == ["a_file"]


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["simulate", "paper_sync", "--output", "{no}/run.npz"], "--output folder"),
        (["animate", "{run}", "--html", "{no}/run.html"], "--html folder"),
        (["animate", "{run}", "--gif", "{no}/run.gif"], "--gif folder"),
    ],
)
def test_output_file_in_a_missing_folder_exits_2(
    capsys, tmp_path, small_run, argv, message
):
    argv = [a.format(no=tmp_path / "no", run=small_run) for a in argv]
    code, out, err = _run(capsys, *argv)
    assert code == 2 and out == ""
    missing = tmp_path / "no"
    assert err == f"drake-formation: error: {message} does not exist: {missing}\n"


def test_montecarlo_output_is_a_deprecated_output_dir(capsys, tmp_path):
    study = tmp_path / "study"
    code, out, err = _run(
        capsys,
        *["montecarlo", "paper_sync", *SMALL, "--set", "duration=0.05"],
        *["--samples", "1", "--serial", "--quiet", "--batch", "1"],
        *["--output", str(study)],
    )
    assert code == 0, err
    assert err == (
        "drake-formation: warning: montecarlo --output DIR is deprecated; "
        "use --output-dir DIR\n"
    )
    assert (study / "summary.md").is_file()
    assert f"wrote {study / 'summary.md'}" in out


def test_montecarlo_needs_an_output_dir(capsys):
    code, _, err = _run(capsys, "montecarlo", "paper_sync", "--samples", "1")
    assert code == 2
    assert err == (
        "drake-formation: error: the following arguments are required: --output-dir\n"
    )


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["/no/run.npz"], "RUN.npz not found"),
        (["README.md"], "README.md is not a result written by simulate (a .npz file)"),
    ],
)
def test_animate_bad_input(capsys, argv, message):
    os.chdir(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    code, _, err = _run(capsys, "animate", *argv)
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err


def test_simulate_does_not_replace_a_result_unless_told(capsys, tmp_path):
    path = tmp_path / "run.npz"
    path.write_bytes(b"an earlier run")
    argv = ["simulate", "paper_sync", *SMALL, "--output", str(path), "--quiet"]
    code, _, err = _run(capsys, *argv)
    assert code == 2 and path.read_bytes() == b"an earlier run"
    assert err == (
        f"drake-formation: error: {path} exists: pass --overwrite to replace it, "
        "or another --output\n"
    )
    code, _, err = _run(capsys, *argv, "--overwrite")
    assert code == 0, err
    assert np.load(path)["t"][-1] == pytest.approx(0.2)


def test_diagram_needs_an_output_dir(capsys, tmp_path, monkeypatch):
    # Its default was the repository's tracked diagrams/ folder.
    monkeypatch.chdir(tmp_path)
    code, _, err = _run(capsys, "diagram", "paper_sync")
    assert code == 2 and list(tmp_path.iterdir()) == []
    assert err == (
        "drake-formation: error: the following arguments are required: --output-dir\n"
    )


@pytest.mark.parametrize(
    ("write", "message"),
    [
        (lambda f: f.write(b"\x00\x01 not numpy"), r"\(a .npz file\)$"),
        (lambda f: np.save(f, np.zeros(3)), "is a NumPy array, not a result"),
        (
            lambda f: np.savez(f, q=np.zeros(3)),
            "is not a result written by simulate: it lacks t, v, theta, omega ...",
        ),
    ],
    ids=["bytes", "npy", "other-npz"],
)
def test_animate_on_a_file_that_is_not_a_run(capsys, tmp_path, write, message):
    path = tmp_path / "other.npz"
    with open(path, "wb") as f:
        write(f)
    code, _, err = _run(capsys, "animate", str(path))
    assert code == 2, err
    assert re.search(message, err.strip()), err
    assert "pickle" not in err and len(err.strip().splitlines()) == 1


def test_a_command_without_a_scenario_asks_for_one(capsys):
    # Before: the overrides were checked against every bundled scenario
    # first, and one of them was blamed.
    code, _, err = _run(capsys, "simulate", "--set", "duration=0.1")
    assert code == 2
    assert err == (
        "drake-formation: error: simulate needs a scenario: a bundled one's name "
        "(see `drake-formation list`) or a YAML file, e.g. drake-formation "
        "simulate paper_sync\n"
    )


def test_montecarlo_takes_the_scenario_after_compare(capsys, tmp_path):
    study = tmp_path / "study"
    code, _, err = _run(
        capsys,
        *["montecarlo", "--compare", "controller.beta=0", "paper_sync", *SMALL],
        *["--set", "duration=0.05", "--samples", "1", "--serial", "--quiet"],
        *["--batch", "1", "--output-dir", str(study)],
    )
    assert code == 0, err
    assert "controller.beta=0" in (study / "summary.md").read_text()


def test_a_run_stopped_early_exits_3_and_writes_its_result(capsys, tmp_path):
    path = tmp_path / "run.npz"
    code, _, err = _run(
        capsys,
        "simulate",
        "--scenario",
        "paper_sync",
        *SMALL,
        "--set",
        "controller.K_r=1e6",
        "--output",
        str(path),
        "--quiet",
    )
    assert code == 3
    assert "run stopped early" in err and "robot" in err
    assert len(err.strip().splitlines()) == 1
    with np.load(path) as data:
        assert not bool(data["complete"])


def test_a_closed_pipe_is_not_an_error():
    # `drake-formation list | head -1`: the reader may go away before the
    # command writes. Closing our end at once makes the write fail.
    process = subprocess.Popen(
        [sys.executable, "-m", "drake_formation.cli", "list"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    process.stdout.close()
    _, err = process.communicate(timeout=120)
    assert process.returncode == 0, err
    assert err == b""
