"""A user's broken USD file: the error names the file and, for a syntax error, the line and column the parser
stopped at; the command-line tools exit with it instead of a traceback."""

from __future__ import annotations

import pytest

pytest.importorskip("pxr")

from usd.stage_file import open_stage  # noqa: E402

# line 9, column 41: the ']' that should close the tuple "(1, 2, 3" (4 spaces + 36 characters before it)
BROKEN = """#usda 1.0
(
    defaultPrim = "World"
)

def Xform "World"
{
    custom double a = 1
    double3 xformOp:translate = (1, 2, 3]
}
"""


def test_syntax_error_names_file_line_and_column(tmp_path):
    path = tmp_path / "broken.usda"
    path.write_text(BROKEN)
    with pytest.raises(ValueError, match=r"broken\.usda: cannot open USD stage \(line 9, column 41: .*'\]'") as e:
        open_stage(path)
    assert "pxrInternal" not in str(e.value) and "Failed to open layer" not in str(e.value)
    # the same file, fixed, opens: the error is about the ']' and nothing else
    path.write_text(BROKEN.replace("3]", "3)"))
    assert open_stage(path).GetPrimAtPath("/World").IsValid()


def test_missing_and_foreign_files(tmp_path):
    with pytest.raises(ValueError, match=r"nope\.usda: no such file"):
        open_stage(tmp_path / "nope.usda")
    text = tmp_path / "notes.usda"
    text.write_text("hello\n")
    with pytest.raises(ValueError, match=r"notes\.usda: cannot open USD stage \(.*not a valid usda layer\)"):
        open_stage(text)
    other = tmp_path / "clip.bvh"
    other.write_text("HIERARCHY\n")
    with pytest.raises(ValueError, match=r"clip\.bvh: cannot open USD stage \(Cannot determine file format"):
        open_stage(other)


@pytest.mark.parametrize("cmd", ["check", "show"])
def test_scene_cli_broken_file_exits_2_without_traceback(cmd, tmp_path, capsys):
    from usd.scene import main

    path = tmp_path / "broken.usda"
    path.write_text(BROKEN)
    assert main([cmd, str(path)]) == 2
    err = capsys.readouterr().err
    assert "broken.usda" in err and "line 9, column 41" in err and "Traceback" not in err
