"""Untrusted text files for the dataset readers: size bound, missing, not UTF-8; one clear error naming the file."""

from __future__ import annotations

import re

import pytest

import kinetext.io.mmm as mmm
from kinetext.io.textfile import read_utf8
from kinetext.motion.types import MotionFormatError


def test_reads_utf8_text(tmp_path):
    p = tmp_path / "t.txt"
    p.write_bytes("a person walks#a/DET#0#0\nsecond line é\n".encode())
    assert read_utf8(p, "text file", 1000).splitlines() == ["a person walks#a/DET#0#0", "second line é"]


def test_errors_name_the_file_and_the_kind(tmp_path):
    p = tmp_path / "big.txt"
    p.write_text("x" * 11)
    with pytest.raises(MotionFormatError, match=f"^{re.escape(str(p))}: file is 11 bytes, more than the 10 a split"):
        read_utf8(p, "split file", 10)
    with pytest.raises(MotionFormatError, match=r"missing.txt: split file not found$"):
        read_utf8(tmp_path / "missing.txt", "split file", 10)
    with pytest.raises(MotionFormatError, match="cannot read split file"):
        read_utf8(tmp_path, "split file", 10**6)  # a folder
    bad = tmp_path / "bad.txt"
    bad.write_bytes(b"ok\xff")
    with pytest.raises(MotionFormatError, match="bad.txt: not UTF-8 text at byte 2"):
        read_utf8(bad, "text file", 100)


def test_an_oversized_json_file_is_reported_once(tmp_path, monkeypatch):
    p = tmp_path / "00001_annotations.json"
    p.write_text('["a person walks"]')
    monkeypatch.setattr(mmm, "MAX_JSON_BYTES", 5)
    with pytest.raises(MotionFormatError) as err:
        mmm.read_annotations(p)
    assert str(err.value) == f"{p}: file is 18 bytes, more than the 5 a annotations file may have"
