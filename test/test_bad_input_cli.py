"""Bad command-line input (issue 6 §1, CLI row): unknown law, speeds <= 0 or above the limit, an output
folder that cannot be written, non-monotonic CSV input.

Every case runs the real command (``python -m valvetrain_twin.cli`` in a subprocess, cwd = a temp
folder) and asserts a non-zero exit, stderr of one line ``valvetrain-twin: error: ...`` naming the
fault (option, value, limit) and no traceback; argparse's own errors (a value that is not a number)
end in one ``error:`` line after the usage.

Speed limit (valvetrain_twin.config.check_engine_rpm): an engine speed must be > 0 and at most
2 x the engine's overspeed (``engine.overspeed_rpm``, 2 x 2300 = 4600 rpm for config/dmu_engine.yaml)
when a config gives it, else at most 20 000 rpm, the physical bound of engines with valve springs.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from valvetrain_twin.config import MAX_ENGINE_RPM, load_yaml

REPO = Path(__file__).resolve().parent.parent
DMU = REPO / "config" / "dmu_engine.yaml"
OVERSPEED = float(load_yaml(DMU)["engine"]["overspeed_rpm"])


def cli(*args, cwd=None, timeout=120, env=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "valvetrain_twin.cli", *map(str, args)], capture_output=True,
                          text=True, timeout=timeout, cwd=cwd, env=env)


def one_line_error(r: subprocess.CompletedProcess, *needles: str) -> str:
    assert r.returncode == 2, f"exit {r.returncode}\nstdout: {r.stdout}\nstderr: {r.stderr}"
    assert "Traceback" not in r.stderr + r.stdout, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, f"stderr is not one line:\n{r.stderr}"
    assert lines[0].startswith("valvetrain-twin: error: "), lines[0]
    for n in needles:
        assert n in lines[0], f"{n!r} not in {lines[0]!r}"
    return lines[0]


def argparse_error(r: subprocess.CompletedProcess, *needles: str) -> str:
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    last = r.stderr.strip().splitlines()[-1]
    assert "error:" in last and all(n in last for n in needles), r.stderr
    return last


def test_every_command_is_registered():
    """All commands exist now: a missing one fails here instead of skipping its bad-input tests."""
    from valvetrain_twin.cli import COMMANDS, build_parser, command_name

    sub = next(a for a in build_parser()._actions if a.dest == "command")  # noqa: SLF001
    assert set(sub.choices) == {command_name(c) for c in COMMANDS}
    assert command_name("bench_import") == "import" and command_name("float_speed") == "float-speed"


LAW = ["profile", "--law", "cycloidal", "--lift", "10", "--rise-angle", "60"]


# ------------------------------------------------------------------------------------ unknown law
def test_unknown_law_names_it_with_did_you_mean(tmp_path):
    line = one_line_error(cli("profile", "--law", "cycloidl", "--lift", "10", "--rise-angle", "60", cwd=tmp_path),
                          "unknown cam law 'cycloidl'", "did you mean 'cycloidal'")
    assert "modified-trapezoidal" in line  # the list of laws: what to do
    one_line_error(cli("profile", "--law", "bezier", "--lift", "10", "--rise-angle", "60", cwd=tmp_path),
                   "unknown cam law 'bezier'", "choose one of")
    # a law name in the config: the YAML path
    one_line_error(cli("profile", "--config", DMU, "--event", "intake", "--set", "events.intake.rise.law=trapezoid",
                       cwd=tmp_path), "events.intake.rise.law", "unknown cam law")


def test_law_arguments_out_of_range(tmp_path):
    for args, needles in (((*LAW[:4], "0", *LAW[5:]), ("--lift 0",)), ((*LAW[:4], "-3", *LAW[5:]), ("--lift -3",)),
                          ((*LAW[:6], "0"), ("--rise-angle 0",)), ((*LAW[:6], "400"), ("--rise-angle 400",)),
                          ((*LAW[:4], "nan", *LAW[5:]), ("--lift nan", "finite"))):
        one_line_error(cli(*args, cwd=tmp_path), *needles)
    argparse_error(cli(*LAW[:4], "ten", *LAW[5:], cwd=tmp_path), "--lift", "invalid float value")


# ------------------------------------------------------------------------------------------ speeds
@pytest.mark.parametrize("rpm,needles", [
    ("0", ("--rpm 0", "> 0")), ("-600", ("--rpm -600", "> 0")), ("nan", ("--rpm nan",)), ("inf", ("--rpm inf",)),
    (f"{MAX_ENGINE_RPM * 1.5:g}", ("above the limit 20000 rpm", "physical bound")),
])
def test_profile_law_speed(rpm, needles, tmp_path):
    one_line_error(cli(*LAW, "--rpm", rpm, cwd=tmp_path), *needles)


def test_profile_event_speed_limit_is_twice_the_overspeed(tmp_path):
    limit = 2 * OVERSPEED
    ok = cli("profile", "--config", DMU, "--event", "exhaust", "--rpm", f"{limit:g}", cwd=tmp_path)
    assert ok.returncode == 0, ok.stderr
    one_line_error(cli("profile", "--config", DMU, "--event", "exhaust", "--rpm", f"{limit * 1.01:g}", cwd=tmp_path),
                   f"above the limit {limit:g} rpm", f"overspeed {OVERSPEED:g} rpm", "engine.overspeed_rpm")
    one_line_error(cli("profile", "--config", DMU, "--event", "exhaust", "--rpm", "-1", cwd=tmp_path), "--rpm -1")


def test_simulate_speed_limits(tmp_path):
    for rpm, needles in (("0", ("--rpm",)), ("-100", ("--rpm",)), ("nan", ("--rpm",)),
                         (f"{2 * OVERSPEED * 1.05:g}", ("--rpm", "limit"))):
        one_line_error(cli("simulate", "--config", DMU, "--rpm", rpm, cwd=tmp_path), *needles)
    limit = f"above the limit {2 * OVERSPEED:g} rpm"
    one_line_error(cli("sweep", "--config", DMU, "--rpm-from", "1000", "--rpm-to", "30000", "--rpm-step", "100",
                       cwd=tmp_path), "--rpm-to 30000", limit)
    one_line_error(cli("sweep", "--config", DMU, "--rpm-from", "-1000", "--rpm-to", "2000", "--rpm-step", "100",
                       cwd=tmp_path), "--rpm-from")
    one_line_error(cli("sweep", "--config", DMU, "--rpm-from", "1000", "--rpm-to", "2000", "--rpm-step", "0",
                       cwd=tmp_path), "--rpm-step")
    one_line_error(cli("sweep", "--config", DMU, "--rpm-from", "2000", "--rpm-to", "1000", "--rpm-step", "10",
                       cwd=tmp_path), "--rpm-to 1000", "below --rpm-from")
    one_line_error(cli("float-speed", "--config", DMU, "--rpm-to", "9000", cwd=tmp_path), "--rpm-to 9000", limit)
    one_line_error(cli("float-speed", "--config", DMU, "--rpm-from", "0", cwd=tmp_path), "--rpm-from")
    one_line_error(cli("float-speed", "--config", DMU, "--resolution", "nan", cwd=tmp_path), "--resolution")


def test_demo_duration_and_time_scale(tmp_path):
    for args, needles in ((("--duration", "0"), ("--duration",)), (("--duration", "-5"), ("--duration",)),
                          (("--time-scale", "0"), ("--time-scale",)), (("--time-scale", "1e6"), ("--time-scale",)),
                          (("--domain-id", "300"), ("--domain-id",))):
        one_line_error(cli("demo", *args, "--out", tmp_path / "run", cwd=tmp_path, timeout=60), *needles)
    assert not (tmp_path / "run").exists(), "a refused demo must not create its run folder"


def test_replay_and_record_numbers(tmp_path):
    one_line_error(cli("replay", tmp_path / "nope", "--rate", "0", cwd=tmp_path), "--rate")
    one_line_error(cli("replay", tmp_path / "nope", "--rate", "-2", cwd=tmp_path), "--rate")
    # a bag fault is the command's one line (valvetrain-twin: error:), not the node's "[replay] error:"
    one_line_error(cli("replay", tmp_path / "nope", cwd=tmp_path), str(tmp_path / "nope"), "does not exist")
    (tmp_path / "src").mkdir()
    bag = _bag(tmp_path / "src")
    one_line_error(cli("replay", bag, "--topics", "no/such_topic", cwd=tmp_path), "--topics no/such_topic",
                   "valvetrain/samples")
    for args, name in ((("--duration", "-1"), "--duration"), (("--flush-period", "0"), "--flush-period"),
                       (("--split-size-mb", "-1"), "--split-size-mb"), (("--split-duration", "nan"), "--split-duration")):
        one_line_error(cli("record", "--out", tmp_path / "bag", *args, cwd=tmp_path, timeout=60), name)
    assert not (tmp_path / "bag").exists()


# -------------------------------------------------------------------- output that cannot be written
def _blocked_paths(tmp_path: Path) -> dict[str, Path]:
    """Paths no process can create, even as root (chmod does not stop root): under a regular file,
    an existing regular file used as a folder, and under /proc (no new entries there)."""
    f = tmp_path / "a_file"
    f.write_text("x")
    return {"under-a-file": f / "sub", "is-a-file": f, "proc": Path("/proc/valvetrain_twin_out")}


def _bag(tmp_path: Path) -> Path:
    from benchmarks._synthetic_bags import twin_messages, write_synthetic_bag

    b = tmp_path / "bag"
    write_synthetic_bag(b, twin_messages(rpm_start=1200, duration=0.4))
    return b


def test_unwritable_output_every_command(tmp_path):
    bag = _bag(tmp_path)
    blocked = _blocked_paths(tmp_path)
    for kind, p in blocked.items():
        one_line_error(cli("figures", "--out", p, cwd=tmp_path), "--out", str(p), "cannot create")
        one_line_error(cli("analyze", bag, "--out", p, cwd=tmp_path), "--out", str(p))
        one_line_error(cli("demo", "--duration", "1", "--out", p, cwd=tmp_path, timeout=60), "--out", str(p))
        one_line_error(cli("record", "--repair", bag, "--out", p, cwd=tmp_path), str(p))
        png = p / "x.png" if kind != "is-a-file" else p.parent / "a_file" / "x.png"
        one_line_error(cli(*LAW, "--plot", png, cwd=tmp_path), "--plot", "cannot write")
        one_line_error(cli("simulate", "--config", DMU, "--rpm", "1500", "--csv", p / "s.csv", cwd=tmp_path),
                       "--csv", "cannot write")
        one_line_error(cli("simulate", "--config", DMU, "--rpm", "1500", "--plot", p / "s.png", cwd=tmp_path),
                       "--plot", "cannot write")
        one_line_error(cli("sweep", "--config", DMU, "--rpm-from", "1000", "--rpm-to", "1100", "--rpm-step", "100",
                           "--processes", "1", "--plot", p / "s.png", cwd=tmp_path), "--plot", "cannot write")
    assert (tmp_path / "a_file").read_text() == "x", "the file in the way must be left alone"


def test_analyze_checks_its_output_before_writing_anything(tmp_path):
    bag = _bag(tmp_path)
    before = sorted(p.name for p in tmp_path.iterdir())
    one_line_error(cli("analyze", bag, "--out", "/proc/x/y", cwd=tmp_path), "/proc/x/y")
    assert sorted(p.name for p in tmp_path.iterdir()) == before


# --------------------------------------------------------------------------------- non-monotonic CSV
def _lift_table(tmp_path: Path, edit) -> Path:
    src = (REPO / "config" / "measured_lift_example.csv").read_text().splitlines()
    head = [ln for ln in src if not ln[:1].isdigit()]
    rows = [ln for ln in src if ln[:1].isdigit()]
    rows = edit(rows)
    p = tmp_path / "table.csv"
    p.write_text("\n".join(head + rows) + "\n")
    return p


def test_lift_table_not_increasing(tmp_path):
    def swap(rows):
        rows[40], rows[41] = rows[41], rows[40]
        return rows

    def dup(rows):
        rows[60] = rows[59]
        return rows

    def text(rows):
        rows[10] = "12.0,abc"
        return rows

    one_line_error(cli("profile", "--table", _lift_table(tmp_path, swap), cwd=tmp_path), "table.csv", "row",
                   "increase")
    one_line_error(cli("profile", "--table", _lift_table(tmp_path, dup), cwd=tmp_path), "table.csv", "increase")
    one_line_error(cli("profile", "--table", _lift_table(tmp_path, text), cwd=tmp_path), "table.csv")
    one_line_error(cli("profile", "--table", tmp_path / "none.csv", cwd=tmp_path), "none.csv")


def test_speed_trace_not_increasing_is_refused_before_any_node_starts(tmp_path):
    trace = tmp_path / "trace.csv"
    trace.write_text("time_s,engine_rpm\n0.0,700\n1.0,900\n0.5,1000\n2.0,1200\n")
    r = cli("demo", "--profile", "csv", "--trace", trace, "--duration", "2", "--out", tmp_path / "run",
            cwd=tmp_path, timeout=60)
    one_line_error(r, "trace.csv", "time_s must strictly increase")
    fast = tmp_path / "fast.csv"
    fast.write_text(f"time_s,engine_rpm\n0.0,700\n1.0,{2 * OVERSPEED * 1.5:g}\n")
    one_line_error(cli("demo", "--profile", "csv", "--trace", fast, "--duration", "2", "--out", tmp_path / "run",
                       cwd=tmp_path, timeout=60), "fast.csv", "limit")
    assert not (tmp_path / "run").exists() or not any(p.suffix == ".log" for p in (tmp_path / "run").iterdir()), \
        "no node may have been started"


@pytest.mark.skipif(not __import__("os").path.exists("/dev/full"), reason="needs /dev/full")
@pytest.mark.parametrize("command", [["simulate", "--rpm", "1500"], ["sweep", "--rpm-from", "1000", "--rpm-to", "1100",
                                                                      "--rpm-step", "100"]])
def test_plot_to_a_full_disk_is_an_error_not_a_success(command, capsys):
    """`--plot /dev/full` reported success: matplotlib's own file write hid the ENOSPC (issue 11 §8)."""
    from valvetrain_twin.cli import main

    assert main([*command, "--plot", "/dev/full"]) == 2
    err = capsys.readouterr().err
    assert "--plot '/dev/full': cannot write the file (No space left on device)" in err


def test_string_parameters_that_read_as_numbers_stay_strings():
    """`record --out 123` was refused: `-p output:=123` is read by ROS as an integer."""
    import yaml

    from valvetrain_twin.demo import ros_value

    for v in ("123", "1.5", "true", "null", "[1]", "", "bags/x", "a b", "/tmp/123"):
        assert yaml.safe_load(ros_value(v)) == v, (v, ros_value(v))


def test_out_of_memory_is_a_user_error_with_what_to_do(monkeypatch, capsys):
    """A MemoryError was reported as an 'internal error' (a bug) (issue 11 §8)."""
    from valvetrain_twin import cli

    def boom(_args):
        raise MemoryError()

    parser = cli.build_parser()
    args = parser.parse_args(["simulate", "--rpm", "1500"])
    monkeypatch.setattr(cli, "build_parser", lambda: type("P", (), {"parse_args": lambda self, a: args})())
    monkeypatch.setattr(args, "func", boom)
    assert cli.main(["simulate", "--rpm", "1500"]) == 2
    err = capsys.readouterr().err
    assert "out of memory" in err and "internal error" not in err and "coarser --spacing" in err
