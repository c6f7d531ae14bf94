"""Atomic output: nothing partial is left behind, inputs are never overwritten."""

from __future__ import annotations

import os
import stat

import pytest

from musclemotion.atomic import atomic_open, atomic_path, check_not_input
from musclemotion.errors import MusclemotionError


def test_failed_write_leaves_nothing(tmp_path):
    target = tmp_path / "out.csv"
    with pytest.raises(RuntimeError), atomic_open(target) as fh:
        fh.write("half")
        raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


def test_failed_write_keeps_the_old_file(tmp_path):
    target = tmp_path / "out.csv"
    target.write_text("old")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("new")
        raise RuntimeError("boom")
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.csv"]


def test_success_renames_with_the_usual_mode(tmp_path):
    target = tmp_path / "out.bvh"
    with atomic_path(target) as tmp:
        assert tmp.suffix == ".bvh" and tmp.parent == tmp_path
        tmp.write_text("data")
    assert target.read_text() == "data"
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(target.stat().st_mode) == 0o666 & ~mask


def test_missing_folder_is_a_clear_error(tmp_path):
    with pytest.raises(MusclemotionError, match="does not exist"), \
            atomic_path(tmp_path / "nope" / "x.csv"):
        pass


def test_refuses_to_overwrite_an_input(tmp_path):
    src = tmp_path / "a.amc"
    src.write_text("x")
    with pytest.raises(MusclemotionError, match="refusing to overwrite"):
        check_not_input(tmp_path / "." / "a.amc", tmp_path / "b.asf", src)
    link = tmp_path / "link.amc"
    link.symlink_to(src)
    with pytest.raises(MusclemotionError):
        check_not_input(link, src)
    check_not_input(tmp_path / "c.amc", src)
