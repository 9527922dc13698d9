"""sbwbus.readmeblock: the generated blocks of the README, read back and rewritten in place."""

from __future__ import annotations

import pytest

from sbwbus.readmeblock import block, print_or_update, replace_block, update_file

BEGIN, END = "<!-- x:begin -->", "<!-- x:end -->"
PROG = "python -m x"
PAGE = f"# Title\n\nbefore\n{BEGIN}\n\n  old block\n\n{END}\n\nafter {END}\n"


def test_block_is_the_stripped_text_between_the_markers():
    assert block(PAGE, BEGIN, END) == "old block"
    with pytest.raises(ValueError):
        block("no markers", BEGIN, END)


def test_replace_block_keeps_the_rest_of_the_text():
    text = replace_block(PAGE, BEGIN, END, "new\nblock")
    assert text == f"# Title\n\nbefore\n{BEGIN}\nnew\nblock\n{END}\n\nafter {END}\n"
    assert block(text, BEGIN, END) == "new\nblock"
    assert replace_block(text, BEGIN, END, "new\nblock") == text          # idempotent


def test_update_file(tmp_path):
    path = tmp_path / "README.md"
    path.write_text(PAGE)
    update_file(path, BEGIN, END, "table")
    assert path.read_text() == replace_block(PAGE, BEGIN, END, "table")


def test_print_or_update_prints_or_writes_between_the_markers(tmp_path, capsys):
    seen = []

    def render(args):
        seen.append(args)
        return "rendered " + " ".join(args)

    assert print_or_update(["a.json", "b.json"], render, BEGIN, END, prog=PROG) == 0
    assert capsys.readouterr().out == "rendered a.json b.json\n"
    path = tmp_path / "README.md"
    path.write_text(PAGE)
    assert print_or_update(["a.json", "--update", str(path), "b.json"], render, BEGIN, END, prog=PROG) == 0
    assert capsys.readouterr().out == ""
    assert block(path.read_text(), BEGIN, END) == "rendered a.json b.json"
    assert seen == [["a.json", "b.json"], ["a.json", "b.json"]]


@pytest.mark.parametrize("argv, message", [
    ([], "the following arguments are required: FILE"),
    (["a.json", "--update"], "argument --update: expected one argument"),
    (["a.json", "-x"], "unrecognized arguments: -x"),
    (["a.json", "b.json"], "unrecognized arguments: b.json"),
])
def test_print_or_update_refuses_a_bad_command_line_in_one_line(argv, message, capsys):
    def render(args):
        raise AssertionError("rendered despite a bad command line")

    assert print_or_update(argv, render, BEGIN, END, prog=PROG, nargs=1) == 2
    captured = capsys.readouterr()
    assert captured.err == f"{PROG}: error: command line: {message}\n" and not captured.out
