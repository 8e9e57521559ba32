"""``rirl init`` never writes through a symlink, with or without ``--force`` (issue 25,
item 4): a destination that is a symlink, or an output folder that is one, is refused with one
line naming it and exit code 2, and nothing is written where the link points."""

import os

import pytest
from typer.testing import CliRunner

from robust_irl_cli.cli import app
from robust_irl_cli.errors import UserError
from robust_irl_cli.stages import starter
from robust_irl_cli.stages.starter import write_starter

runner = CliRunner()
NAMES = ["config.yaml", "map.pgm", "map.yaml"]


def _init(*args):
    return runner.invoke(app, ["init", *map(str, args)])


def _one_line(res, *words):
    assert res.exit_code == 2, res.output
    [line] = res.stderr.strip().splitlines()
    assert line.startswith("rirl: error: ")
    for w in words:
        assert w in line, (w, line)
    return line


@pytest.mark.parametrize("force", [False, True])
@pytest.mark.parametrize("name", NAMES)
def test_a_dangling_symlink_at_a_destination_is_not_written_through(tmp_path, name, force):
    out, outside = tmp_path / "out", tmp_path / "outside"
    out.mkdir()
    outside.mkdir()
    (out / name).symlink_to(outside / "planted")
    res = _init(out, *(["--force"] if force else []))
    _one_line(res, str(out / name), "symlink")
    assert not (outside / "planted").exists()
    assert sorted(p.name for p in out.iterdir()) == [name]  # nothing else written either


@pytest.mark.parametrize("name", NAMES)
def test_force_does_not_overwrite_a_symlink_s_target(tmp_path, name):
    out = tmp_path / "out"
    out.mkdir()
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    (out / name).symlink_to(victim)
    res = _init(out, "--force")
    _one_line(res, str(out / name), "symlink")
    assert victim.read_text() == "precious\n"
    assert (out / name).is_symlink()


def test_an_output_folder_that_is_a_symlink_is_refused(tmp_path):
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    link = tmp_path / "out"
    link.symlink_to(elsewhere)
    for args in ([link], [link, "--force"]):
        _one_line(_init(*args), str(link), "symlink")
    assert list(elsewhere.iterdir()) == []


def test_a_folder_init_creates_is_never_a_planted_symlink(tmp_path, monkeypatch):
    """A symlink planted at a folder init is creating, between its check and its writes (a
    race), is not followed: the write is refused and nothing lands where it points."""
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    target = tmp_path / "a" / "b"
    real_mkdir = os.mkdir

    def planting_mkdir(path, mode=0o777, *, dir_fd=None):
        if os.fspath(path) in ("b", os.fspath(target)):  # another user wins the race
            os.symlink(elsewhere, target)
            raise FileExistsError(path)
        return real_mkdir(path, mode, dir_fd=dir_fd)

    monkeypatch.setattr(starter.os, "mkdir", planting_mkdir)
    with pytest.raises(UserError, match="symlink"):
        write_starter(target, "corridor")
    assert list(elsewhere.iterdir()) == []


def test_init_still_writes_and_replaces_real_files(tmp_path):
    out = tmp_path / "new" / "deeper"
    res = _init(out)
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in out.iterdir()) == NAMES
    (out / "map.pgm").write_text("mine")
    (out / "config.yaml").write_text("mine\n")
    hard = tmp_path / "hardlinked.txt"
    os.link(out / "config.yaml", hard)  # --force replaces the name, never writes into the file
    assert _init(out, "--force").exit_code == 0
    assert (out / "map.pgm").read_bytes()[:2] == b"P5"
    assert hard.read_text() == "mine\n" and (out / "config.yaml").read_text() != "mine\n"
    mask = os.umask(0)
    os.umask(mask)
    assert all((out / n).stat().st_mode & 0o777 == 0o666 & ~mask for n in NAMES)
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temporaries left
