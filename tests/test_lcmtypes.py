"""The message definitions keep their conventions, and every language gets them."""

from __future__ import annotations

import re
import zipfile
from pathlib import Path

import pytest

from fgrl.transport import msgs

ROOT = Path(__file__).resolve().parents[1]
TYPES = sorted((ROOT / "lcmtypes").glob("*.lcm"))
FIELD = re.compile(r"^\s*(?!const\b|package\b)([A-Za-z_][\w.]*)\s+([A-Za-z_]\w*)(\[[^\]]+\])?\s*;")


@pytest.mark.parametrize("path", TYPES, ids=lambda p: p.name)
def test_one_struct_per_file_named_after_it_utime_first_commented_fields(path):
    text = path.read_text()
    structs = re.findall(r"struct\s+(\w+)", text)
    assert structs == [path.stem], "one struct per file, named after the file"
    assert "package fgrl_msgs;" in text
    lines = text.splitlines()
    fields = [(i, FIELD.match(line)) for i, line in enumerate(lines)]
    fields = [(i, m) for i, m in fields if m]
    assert fields, "no fields found"
    if path.stem not in ("obstacle_t", "robot_start_t"):  # nested types carry no time
        assert fields[0][1].group(2) == "utime", "utime comes first"
    names = [m.group(2) for _, m in fields]
    for i, m in fields:
        assert lines[i - 1].strip().startswith("//"), f"{m.group(2)}: no comment (with units) above it"
        if m.group(3):  # a variable array: its count comes before it
            count = m.group(3).strip("[]")
            assert count in names[: names.index(m.group(2))], f"{m.group(2)}: count {count} must come first"


def test_python_types_round_trip():
    scan = msgs.laser_scan_t()
    scan.robot, scan.seq, scan.num_ranges, scan.ranges = "r0", 3, 2, [1.0, 2.5]
    back = msgs.laser_scan_t.decode(scan.encode())
    assert (back.robot, back.seq, list(back.ranges)) == ("r0", 3, [1.0, 2.5])


def test_java_classes_for_lcm_spy_are_built():
    jar = ROOT / "build" / "java" / "fgrl-lcmtypes.jar"
    assert jar.is_file(), "make sim builds the Java message classes"
    names = set(zipfile.ZipFile(jar).namelist())
    for path in TYPES:
        assert f"fgrl_msgs/{path.stem}.class" in names
