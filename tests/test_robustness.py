"""Issue 7: nothing lost or silently corrupted. Output files are replaced atomically; input
files are never executed, unpickled or allowed to steer writes outside the output folder."""

import ast
import re
from pathlib import Path

import numpy as np
import pytest

from platoon_slam.io import atomic, pointcloud, tum

SRC = Path(__file__).resolve().parents[1] / "src" / "platoon_slam"


def test_a_failed_write_leaves_the_previous_file_whole_and_no_partial_file(tmp_path, monkeypatch):
    path = tmp_path / "lead.tum"
    tum.write(path, np.array([1.0]), np.eye(4)[None])
    before = path.read_bytes()

    def crash(*args):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(atomic.os, "replace", crash)
    with pytest.raises(Exception, match="No space left"):
        tum.write(path, np.arange(5.0), np.repeat(np.eye(4)[None], 5, 0))
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["lead.tum"]


def test_an_error_inside_the_block_deletes_the_temporary_file(tmp_path):
    with pytest.raises(RuntimeError):
        with atomic.replacing(tmp_path / "map.ply") as tmp:
            tmp.write_bytes(b"ply\nformat binary_little_endian 1.0\n")  # half a file, then a crash
            raise RuntimeError("killed")
    assert list(tmp_path.iterdir()) == []


def test_the_temporary_name_keeps_the_suffix_writers_go_by(tmp_path):
    tmp = atomic.temporary_name(tmp_path / "map.laz")
    assert tmp.suffix == ".laz" and tmp.parent == tmp_path and tmp.name.startswith(".")
    pointcloud.write_ply(tmp_path / "map.ply", np.zeros((3, 3)))
    assert pointcloud.read_ply(tmp_path / "map.ply").shape == (3, 3)


WRITE_CALLS = re.compile(r"\.(write_text|write_bytes|savefig|export|savetxt)\(|np\.savez?\(|open\([^)]*['\"][wa]b?['\"]")


def test_every_output_file_goes_through_the_atomic_writer():
    # A writer added later that writes in place would leave a half file on a crash.
    offenders = []
    for path in SRC.rglob("*.py"):
        if path.name == "atomic.py":
            continue
        for number, line in enumerate(path.read_text().splitlines(), start=1):
            code = line.split("#", 1)[0]
            if WRITE_CALLS.search(code) and "tmp" not in code and "atomic." not in code:
                offenders.append(f"{path.relative_to(SRC)}:{number}: {line.strip()}")
    allowed = {"cli.py"}  # w.export(out): the export command's own call into io/export.py
    assert [o for o in offenders if o.split(":")[0] not in allowed] == []


def _calls(tree: ast.AST) -> list[str]:
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            f = node.func
            names.append(f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", ""))
    return names


def test_no_module_evaluates_or_unpickles_anything_an_input_file_holds():
    for path in SRC.rglob("*.py"):
        tree = ast.parse(path.read_text())
        calls = _calls(tree)
        assert "eval" not in calls and "exec" not in calls, path
        if "pickle" in path.read_text() and path.name != "cycles.py":
            assert "load" not in calls and "loads" not in calls, f"{path}: unpickles"
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == "yaml":
                assert node.attr in ("safe_load", "safe_dump", "YAMLError"), f"{path}: yaml.{node.attr}"


def test_the_only_unpickling_reads_our_own_child_process():
    # read_ahead's child parses the recording and pickles the Python objects it built; the
    # parent unpickles only that pipe, never bytes taken from an input file.
    text = (SRC / "datasets" / "cycles.py").read_text()
    assert re.findall(r"pickle\.loads?\(([^)]*)\)", text) == ["child.stdout"]


@pytest.mark.parametrize("name", ["../outside", "/etc/x", "a/b", "..", ""])
def test_robot_names_that_would_write_outside_the_output_folder_are_refused(name):
    from platoon_slam.config import validate_mapping
    from platoon_slam.errors import ConfigError

    with pytest.raises(ConfigError, match="lead"):
        validate_mapping({"lead": name}, "field.yaml")
