"""The job's size before any work (issue 18): refused when it cannot fit, with the estimate; progress on long stages."""

import io

import pytest

from nishita_jax import budget
from nishita_jax.budget import Job, Progress, check_budget, estimate_job, parse_bytes
from nishita_jax.cli import main
from nishita_jax.errors import UsageError

from test_hostile import refused, scene


@pytest.mark.parametrize("text, value", [("4GiB", 4 * 2**30), ("500MB", 500 * 10**6), ("2g", 2 * 10**9), ("1e9", 10**9),
                                         ("1.5 KiB", 1536), ("123", 123)])
def test_sizes_read_with_their_units(text, value):
    assert parse_bytes(text) == value


@pytest.mark.parametrize("text", ["lots", "4 GiBs", "-1GB", "0", "", "GiB"])
def test_a_size_that_is_not_one_is_a_usage_error(text):
    with pytest.raises(UsageError, match="--max-memory"):
        parse_bytes(text)


def test_the_estimate_adds_each_stage_by_its_own_formula():
    n, s, lights = 1000, 50, 3
    job = estimate_job("solve", points=n, targets=s + 20, gathering=s, lights=lights, dense_limit=10**12)
    assert job.dense and job.pairs == n * n and job.light_points == lights * (n + s + 20)
    expected = 400 * 2**20 + 24 * n * n + 17 * s * n + 72 * lights * (n + s + 20)
    assert job.memory == expected
    tiled = estimate_job("solve", points=n, targets=0, gathering=0, lights=0, dense_limit=0)
    assert not tiled.dense and tiled.memory == 400 * 2**20 + n * n // 8 + 16 * 2**20
    render = estimate_job("render", points=0, targets=0, gathering=0, lights=0, pixels=640 * 480, samples=4)
    assert render.rays == 640 * 480 * 4 and render.memory == 400 * 2**20 + 176 * render.rays + 256 * 2**20


def test_check_budget_names_the_limit_and_the_estimate():
    job = Job("solve", points=10**6, targets=0, gathering=0, lights=1, dense=False)
    with pytest.raises(UsageError, match=r"solve job: 1000000 mesh points .* memory about 117 GiB.*more than --max-memory \(1 GiB\)"):
        check_budget(job, 2**30)
    check_budget(job, 2**40)


def test_a_job_beyond_max_memory_is_refused_before_any_work(tmp_path, capsys, monkeypatch):
    import nishita_jax.pipeline as pipeline

    monkeypatch.setattr(pipeline, "prepare", lambda *a, **k: pytest.fail("computed before refusing"))
    path = tmp_path / "s.toml"
    path.write_text(scene())
    for command in (["check"], ["solve"], ["fit"], ["render", "-o", str(tmp_path / "o.png")]):
        refused(capsys, [command[0], str(path), *command[1:], "--max-memory", "1KiB"], "job:", "memory about", "--max-memory (1 KiB)")
    refused(capsys, ["solve", str(path), "--max-memory", "lots"], "--max-memory lots: not a size")


def test_a_job_beyond_the_machine_is_refused_by_check_and_solve(tmp_path, capsys, monkeypatch):
    """Regression: a mid-air grid of 9 million points ran out of memory in solve, and check accepted it
    (here 90 000 points against a machine of 600 MiB: the same route, in a second)."""
    import nishita_jax.pipeline as pipeline

    monkeypatch.setattr(pipeline, "prepare", lambda *a, **k: pytest.fail("computed before refusing"))
    monkeypatch.setattr(budget, "available_memory", lambda: 600 * 2**20)
    path = tmp_path / "s.toml"
    path.write_text(scene(extra='[[grid]]\nname = "air"\norigin = [0.1, 0.1, 1.2]\nu = [2.8, 0, 0]\nv = [0, 1.8, 0]\nnu = 300\nnv = 300\n'))
    for command in ("check", "solve"):
        refused(capsys, [command, str(path)], "90007 sensor and grid points (90001 gather)", "more than the memory free on this machine (600 MiB)")


def test_a_picture_beyond_the_machine_is_refused(tmp_path, capsys, monkeypatch):
    """Regression: a 16384 x 16384 picture at 1024 samples ran out of memory."""
    monkeypatch.setattr(budget, "available_memory", lambda: 8 * 2**30)
    path = tmp_path / "s.toml"
    path.write_text(scene().replace("width = 16\nheight = 12\nsamples = 1", "width = 16384\nheight = 16384\nsamples = 1024"))
    refused(capsys, ["render", str(path), "-o", str(tmp_path / "o.png")], "268435456 pixels x 1024 samples")
    refused(capsys, ["check", str(path)], "render job")
    assert not (tmp_path / "o.png").exists()


def test_progress_prints_rate_and_time_left_only_when_on(monkeypatch):
    out = io.StringIO()
    p = Progress("direct light", 10, quiet=0.0, every=0.0, stream=out)
    p.update(5)
    assert out.getvalue() == ""  # off: the Python API stays silent
    budget.show_progress(True)
    monkeypatch.setattr(budget, "_SHOW", True)  # and off again after the test
    p.update(5)
    p.close()
    text = out.getvalue()
    assert "direct light: 5/10 (50 %), about" in text and "left" in text and text.endswith("\n") and "done in" in text


def test_a_grid_of_millions_is_refused_from_the_counts_in_seconds(tmp_path, capsys, monkeypatch):
    """Regression: a mid-air grid of 9 million points ran out of memory, then took a minute to refuse
    (building 9 million targets first): the counts alone refuse it now."""
    import time

    import nishita_jax.cli as cli

    monkeypatch.setattr(cli, "scene_targets", lambda *a: pytest.fail("built the targets before refusing"))
    monkeypatch.setattr(budget, "available_memory", lambda: 8 * 2**30)
    path = tmp_path / "s.toml"
    path.write_text(scene(extra='[[grid]]\nname = "air"\norigin = [0.1, 0.1, 1.2]\nu = [2.8, 0, 0]\nv = [0, 1.8, 0]\nnu = 3000\nnv = 3000\n'))
    t0 = time.perf_counter()
    for command in ("check", "solve"):
        refused(capsys, [command, str(path)], "solve job", "9000007 sensor and grid points (9000001 gather)", "(8 GiB)")
    assert time.perf_counter() - t0 < 20.0


def test_a_large_scene_file_is_announced_before_it_is_read(tmp_path, capsys, monkeypatch):
    """Regression: 200 000 sensors (12 MB) were read for 90 s without a word."""
    import nishita_jax.cli as cli

    monkeypatch.setattr(cli, "READ_ANNOUNCE_BYTES", 100)
    path = tmp_path / "s.toml"
    path.write_text(scene())
    assert main(["check", str(path)]) == 0
    err = capsys.readouterr().err
    assert err.startswith(f"nishita-jax: reading {path} (0.0 MB): about 0 s before anything else")
