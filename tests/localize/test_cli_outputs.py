"""Output paths on the command line: an existing file where a folder is wanted (or the reverse) is
a one-line error with exit status 2, for every command with an output path."""

from __future__ import annotations

from pathlib import Path

import pytest

from bevloc.cli import main
from bevloc.errors import ConfigError


def _args(command: str, out: Path, tmp: Path) -> list[str]:
    """Arguments that would otherwise run (or fail later, on inputs): the output check comes first."""
    missing = str(tmp / "no-such-input")
    return {
        "localize": ["localize", missing, "--map", missing, "--out", str(out), "--classical"],
        "eval": ["eval", missing, "--out", str(out)],
        "train": ["train", missing, "--out", str(out)],
        "synth": ["synth", str(out)],
        "demo": ["demo", "--out", str(out)],
    }[command]


@pytest.mark.parametrize("command", ["localize", "eval", "train", "synth", "demo"])
def test_output_folder_that_is_a_file(command, tmp_path, capsys):
    out = tmp_path / "results.txt"
    out.write_text("not a folder\n")
    assert main(_args(command, out, tmp_path)) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "Traceback" not in err, err
    assert err.startswith(f"bevloc {command}: error:") and str(out) in err and "is a file" in err
    assert out.read_text() == "not a folder\n"  # untouched


@pytest.mark.parametrize("command", ["localize", "synth"])
def test_output_folder_under_a_file(command, tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    assert main(_args(command, f / "sub" / "dir", tmp_path)) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and str(f) in err and "is a file" in err


def test_export_to_a_folder_is_refused(tmp_path, capsys):
    (tmp_path / "model").mkdir()
    assert main(["export", str(tmp_path / "no-run"), "--out", str(tmp_path / "model")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "is a folder" in err


def test_output_helpers(tmp_path):
    from bevloc._paths import output_dir, output_file

    assert output_dir(tmp_path / "a" / "b").is_dir()
    assert output_dir(tmp_path / "a" / "b") == tmp_path / "a" / "b"  # an existing folder is fine
    assert output_file(tmp_path / "new" / "m.pt") == tmp_path / "new" / "m.pt"
    (tmp_path / "f").write_text("")
    with pytest.raises(ConfigError, match="is a file"):
        output_dir(tmp_path / "f", "OUT_DIR")
    with pytest.raises(ConfigError, match="is a file"):
        output_file(tmp_path / "f" / "m.pt")
