"""Progress where people look: a bar on a terminal, a line every few seconds in a log; `data info`'s PNG."""

import io

import pytest

from conditionnet.cli import main
from conditionnet.datasets.progress import ENV_VAR, LineProgress, progress, progress_mode
from conditionnet.datasets.synthetic import make_synthetic_dataset


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


class Tty(io.StringIO):
    def isatty(self):
        return True


def test_mode_follows_the_stream_and_the_environment(monkeypatch):
    monkeypatch.delenv(ENV_VAR, raising=False)
    assert progress_mode(io.StringIO()) == "lines"
    assert progress_mode(Tty()) == "bar"
    assert progress_mode(Tty(), disable=True) == "off"
    monkeypatch.setenv(ENV_VAR, "lines")
    assert progress_mode(Tty()) == "lines"
    monkeypatch.setenv(ENV_VAR, "sometimes")
    with pytest.raises(ValueError, match=f"{ENV_VAR}='sometimes'.*auto, bar, lines, off"):
        progress_mode(io.StringIO())


def test_lines_come_at_most_once_per_interval(monkeypatch):
    clock, out = Clock(), io.StringIO()
    bar = LineProgress(total=1000, desc="validate", unit="episode", file=out, interval=5.0, clock=clock)
    for i in range(1000):
        clock.t = i * 0.02  # 1000 updates over 20 s
        bar.update(1)
        if i == 400:
            bar.set_postfix(ok=3, fail=1)
    bar.close()
    bar.close()  # idempotent
    lines = out.getvalue().splitlines()
    assert "\r" not in out.getvalue()
    assert len(lines) == 3 + 1  # at 5, 10 and 15 s, then the final line at 19.98 s
    assert lines[0] == "validate: 251/1000 episode (25%), 50.20 episode/s, eta 15 s"
    assert lines[-1] == "validate: 1000/1000 episode (100%), 50.05 episode/s, done in 20 s, ok=3 fail=1"


def test_wrapping_an_iterable_counts_it_and_ends_with_one_line(monkeypatch):
    monkeypatch.delenv(ENV_VAR, raising=False)
    out = io.StringIO()
    items = list(progress(range(7), desc="import folder", unit="episode", file=out))
    assert items == list(range(7))
    assert out.getvalue().splitlines() == [out.getvalue().splitlines()[-1]]
    assert out.getvalue().startswith("import folder: 7/7 episode (100%)")
    quiet = io.StringIO()
    assert list(progress([1, 2], file=quiet, disable=True)) == [1, 2] and quiet.getvalue() == ""


def test_validate_into_a_log_writes_lines_not_carriage_returns(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv(ENV_VAR, raising=False)
    root = make_synthetic_dataset(tmp_path / "d", episodes=12, image_size=32)
    assert main(["data", "validate", str(root)]) == 0
    err = capsys.readouterr().err
    assert "\r" not in err
    progress_lines = [x for x in err.splitlines() if x.startswith("validate:")]
    assert 1 <= len(progress_lines) <= 3 and progress_lines[-1].startswith("validate: 12/12 episode (100%)")


def test_info_draws_class_balance_and_phase_lengths(tmp_path, capsys):
    from PIL import Image

    root = make_synthetic_dataset(tmp_path / "d", episodes=6, failure_rate=0.5, seed=1)
    assert main(["data", "info", str(root)]) == 0
    out = capsys.readouterr().out
    png = root / "info.png"
    assert f"plot: {png}" in out and png.is_file()
    with Image.open(png) as im:
        assert im.size[0] > 800 and im.size[1] > 200
    assert "| phase | segments | min | median | max frames |" in out and "| pre | 6 | 6 | 6 | 6 |" in out
    totals = next(line for line in out.splitlines() if line.startswith("labelled frames:"))
    n = [int(x.split()[-1]) for x in totals.split(": ")[1].split(", ")]
    assert sum(n) == 6 * 12  # pre and post frames of every segment; core frames carry no label
    assert main(["data", "info", str(root), "--plot", str(tmp_path / "elsewhere.png")]) == 0
    assert (tmp_path / "elsewhere.png").is_file() and "elsewhere.png" in capsys.readouterr().out
    png.unlink()
    assert main(["data", "info", str(root), "--no-plot"]) == 0
    assert not png.exists() and "plot:" not in capsys.readouterr().out
