"""The README's form notation as readme_forms.py reads it (fast; the forms themselves run in
test_readme_commands.py)."""

from __future__ import annotations

import pytest

from tests.cli import readme_forms as rf


def lines(text: str, subs: frozenset[str] = frozenset(), always=frozenset()) -> list[str]:
    return [" ".join(line) for line in rf.expand(rf.parse(text, subs), always)]


def test_optional_parts_and_alternatives_each_run_at_least_once():
    assert lines("fesapp export ID --format html|pdf --out DIR [--db URL | --mock]") == [
        "fesapp export ID --format html --out DIR",
        "fesapp export ID --format pdf --out DIR",
        "fesapp export ID --format html --out DIR --db URL",
        "fesapp export ID --format pdf --out DIR --mock",
    ]


def test_clauses_before_a_subcommand_share_the_head():
    subs = frozenset({"list", "archive", "comfort-limit"})
    form = "fesapp patient list [--archived]|archive CODE|comfort-limit CODE [0-10]"
    assert lines(form, subs) == [
        "fesapp patient list",
        "fesapp patient archive CODE",
        "fesapp patient comfort-limit CODE",
        "fesapp patient list --archived",
        "fesapp patient comfort-limit CODE 0-10",
    ]


def test_alternatives_of_subcommands_and_repeats():
    subs = frozenset({"upgrade", "check"})
    assert lines("fesapp db upgrade|check [--db URL]", subs) == [
        "fesapp db upgrade",
        "fesapp db check",
        "fesapp db upgrade --db URL",
        "fesapp db check --db URL",
    ]
    assert lines("fesapp x [--fault SPEC]... [--n N]", always=frozenset({"--n"})) == [
        "fesapp x --n N",
        "fesapp x --fault SPEC --n N",
    ]


def test_tables_and_blocks_are_read_with_their_references():
    readme = "\n".join(
        [
            "## Commands",
            "| command | what |",
            "| --- | --- |",
            "| `fesapp bench control\\|estop` | `fesapp user add NAME`; `estop [--device p24]` |",
            "",
            "```bash",
            "pip install -e . && fesapp --mock",
            "```",
            "```",
            "fesapp not-a-command-block",
            "```",
        ]
    )
    forms = rf.command_tables(readme)
    assert [(f.text, f.reference) for f in forms] == [
        ("fesapp bench control|estop", False),
        ("fesapp user add NAME", True),
        ("fesapp bench estop [--device p24]", False),
    ]
    assert rf.bash_blocks(readme) == ["pip install -e . && fesapp --mock"]


def test_an_unreadable_form_is_an_error():
    with pytest.raises(ValueError):
        rf.parse("fesapp x [--a")
    with pytest.raises(ValueError):
        rf.parse("fesapp x --a]")


def test_an_unknown_placeholder_or_subcommand_fails():
    from tests.cli import test_readme_commands as t

    with pytest.raises(LookupError, match="NEWTHING"):
        t.fill(None, ["fesapp", "simulate", "--x", "NEWTHING"])  # type: ignore[arg-type]
    assert t.subcommand("fesapp frobnicate --x") not in t.RUNNERS
    assert t.subcommand("fesapp [--db URL]") is None and t.subcommand("fesapp --mock") is None
