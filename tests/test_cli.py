"""The ``tensegrity`` command: unusable files exit 2 with one line on stderr, no traceback."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest

from tensegrity_rs.cli import main


def one_line_error(capsys, argv: list[str], match: str) -> None:
    capsys.readouterr()
    assert main(argv) == 2, argv
    err = capsys.readouterr().err
    assert err.startswith("tensegrity: error: ") and err.count("\n") == 1, err
    assert match in err, err


@pytest.fixture
def places(tmp_path: Path) -> dict[str, Path]:
    """A directory, a regular file, and a corrupted and a truncated .npz."""
    (tmp_path / "folder").mkdir()
    (tmp_path / "file").write_text("not a directory")
    (tmp_path / "garbage.npz").write_text("not an npz")
    buffer = io.BytesIO()
    np.savez(buffer, directions=np.eye(3), widths=np.ones(3))
    (tmp_path / "truncated.npz").write_bytes(buffer.getvalue()[:200])
    return {name: tmp_path / name for name in ("folder", "file", "garbage.npz", "truncated.npz")}


def test_generate_refuses_unusable_paths(places, capsys) -> None:
    folder, file = places["folder"], places["file"]
    pool = ["generate", "pool", "--count", "8", "--quiet"]
    # Used to be a raw IsADirectoryError from os.replace.
    one_line_error(capsys, [*pool, "--force", str(folder)], "is a directory")
    # A path under a regular file: root can write anywhere, but not there.
    one_line_error(capsys, [*pool, str(file / "pool.parquet")], "does not exist")
    one_line_error(capsys, ["generate", "inverse", "--pool", str(folder), "x.parquet"], "folder")


def test_course_refuses_unusable_paths(places, capsys, tmp_path) -> None:
    file = places["file"]
    # A raw NotADirectoryError from mkdir before, after the whole course had run; now the
    # output check of generate, before any work.
    one_line_error(
        capsys, ["course", "--no-animation", "--out", str(file / "course")], "does not exist"
    )
    # Was a raw [Errno 17] after the run.
    one_line_error(
        capsys, ["course", "--no-animation", "--out", str(file)], "exists and is not a directory"
    )
    # Used to make every missing folder, from / on.
    missing = tmp_path / "missing" / "course"
    one_line_error(capsys, ["course", "--no-animation", "--out", str(missing)], "does not exist")
    assert not (tmp_path / "missing").exists()
    one_line_error(capsys, ["course", "--predictor", str(places["folder"])], "does not exist")


def test_train_and_evaluate_refuse_unusable_files(places, capsys) -> None:
    pytest.importorskip("torch")
    train = ["train", "--profile", "quick", "--no-progress", "--out", str(places["folder"])]
    for name in ("garbage.npz", "truncated.npz"):
        one_line_error(capsys, [*train, "--arrays", str(places[name])], "is not a readable .npz")
    one_line_error(capsys, [*train, "--arrays", str(places["folder"])], "does not exist")
    missing = str(places["folder"] / "missing-model")
    one_line_error(capsys, ["evaluate", missing, "--no-progress"], "does not exist")


@pytest.mark.parametrize(
    "option, match",
    [
        (["--set", "epochs=abc"], "--set: epochs: must be an integer, got 'abc'"),
        (["--set", "learning_rate=fast"], "--set: learning_rate: must be a real number"),
        (["--set", "refine=maybe"], "--set: refine: must be one of"),
        (["--train-fractions", "abc"], "--train-fractions: must be a real number, got 'abc'"),
        (["--train-fractions", "2"], "--train-fractions: must be in (0, 1], got 2"),
        (["--train-fractions", "0.5,0"], "--train-fractions: must be in (0, 1], got 0"),
        (["--train-fractions", "nan"], "--train-fractions: must be in (0, 1], got nan"),
    ],
)
def test_train_refuses_bad_settings_up_front(tmp_path, capsys, option, match) -> None:
    pytest.importorskip("torch")
    # Were ValueError tracebacks (exit 1); a bad share failed only after the data were made.
    # The huge pool would take minutes to generate: the check must come first.
    out = tmp_path / "runs"
    train = ["train", "--profile", "quick", "--no-progress", "--pool-size", "10000000"]
    one_line_error(capsys, [*train, "--out", str(out), *option], match)
    assert not out.exists()


@pytest.mark.skipif(not hasattr(__import__("signal"), "SIGTERM"), reason="no SIGTERM")
def test_sigterm_stops_a_sharded_job_and_leaves_no_output(tmp_path: Path) -> None:
    # timeout, Slurm and Kubernetes stop jobs with SIGTERM: clean up as after Ctrl-C.
    import signal
    import subprocess
    import sys
    import time

    argv = ["generate", "pool", "--count", "2000000", "--shards", "4", "--threads", "1",
            "--quiet", str(tmp_path / "pool")]  # fmt: skip
    code = f"import sys; from tensegrity_rs.cli import main; sys.exit(main({argv!r}))"
    child = subprocess.Popen([sys.executable, "-c", code], stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while not any(tmp_path.iterdir()) and time.monotonic() < deadline:
            time.sleep(0.1)  # until the job has started writing its temporary folder
        child.send_signal(signal.SIGTERM)
        _, err = child.communicate(timeout=60)
    finally:
        child.kill()
    assert child.returncode == 143 and "terminated" in err, err
    assert list(tmp_path.iterdir()) == []
