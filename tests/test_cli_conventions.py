"""One spelling per option across the four commands (comap-gcs, comap-companion, comap-sitl, comap-sim):
walk every parser (subcommands included) and fail on two visible spellings of one concept or one
spelling with two meanings; the old spellings still work, hidden, with a warning; every comap-gcs
command has examples in its --help, and every example parses."""

from __future__ import annotations

import argparse
import shlex
from collections import defaultdict
from collections.abc import Iterator

import pytest

import companion.cli
import experiments.sim_cli
import sitl_mock.cli
from common.cli_options import SYNONYMS
from gcs.cli import COMMANDS, build_parser


def _parsers() -> dict[str, argparse.ArgumentParser]:
    return {"comap-gcs": build_parser(), "comap-companion": companion.cli._parser(),
            "comap-sitl": sitl_mock.cli._parser(), "comap-sim": experiments.sim_cli.build_parser()}


def _walk(p: argparse.ArgumentParser, path: str) -> Iterator[tuple[str, argparse.Action]]:
    for a in p._actions:
        if isinstance(a, argparse._SubParsersAction):
            for name, sub in a.choices.items():
                yield from _walk(sub, f"{path} {name}")
        elif a.option_strings:
            yield path, a


def _visible() -> list[tuple[str, str, argparse.Action]]:
    """(command, option string, action) of every long option shown in --help."""
    return [(where, s, a) for cli, p in _parsers().items() for where, a in _walk(p, cli)
            if a.help is not argparse.SUPPRESS for s in a.option_strings if s.startswith("--")]


def test_no_two_visible_spellings_of_one_concept() -> None:
    seen = {s: sorted({w for w, o, _ in _visible() if o == s}) for group in SYNONYMS for s in group}
    for one, *old in SYNONYMS:
        shown = [s for s in (one, *old) if seen[s]]
        assert shown in ([], [one]), f"{shown} name one concept; shown in {[seen[s] for s in shown]}"


def test_one_spelling_has_one_meaning() -> None:
    """A spelling is a flag everywhere or takes a value everywhere (``--json`` is a flag; a JSON-lines
    file is ``--jsonl FILE``)."""
    kinds: dict[str, dict[str, list[str]]] = defaultdict(lambda: defaultdict(list))
    for where, s, a in _visible():
        kinds[s]["flag" if a.nargs == 0 else "value"].append(where)
    mixed = {s: dict(k) for s, k in kinds.items() if len(k) > 1}
    assert not mixed, mixed


@pytest.mark.parametrize(("argv", "dest", "want", "old", "new"), [
    (["sitl", "--scenario", "s.yaml", "--all", "--speed", "20"], "speed", 20.0, "--speed", "--speed-factor"),
    (["gcs", "upload", "p.json", "--link", "U1=udpin:127.0.0.1:1", "--tlog-dir", "t"], "tlog_dir", "t",
     "--tlog-dir", "--tlog"),
    (["gcs", "serve", "p.json", "--for", "5"], "duration", 5.0, "--for", "--duration"),
    (["gcs", "keys", "init", "--fleet", "f", "--vehicles", "U1", "--out", "k"], "out", "k",
     "--out", "--output"),
    (["sim", "soak", "--out", "x.md", "--json", "r.jsonl"], "json", "r.jsonl", "--json", "--jsonl"),
])
def test_an_old_spelling_still_works_and_warns(argv: list[str], dest: str, want: object, old: str, new: str,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    cli, *rest = argv
    parser = _parsers()[f"comap-{cli}"]
    args = parser.parse_args(rest)
    assert str(getattr(args, dest)) == str(want)
    err = capsys.readouterr().err
    assert f"{old} is deprecated, use {new}" in err
    assert old not in parser.format_help().replace(new, "")  # hidden from --help


@pytest.mark.parametrize("command", COMMANDS)
def test_every_gcs_command_has_examples_that_parse(command: str) -> None:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices[command]
    epilogs = [sub.epilog] + [q.epilog for a in sub._actions if isinstance(a, argparse._SubParsersAction)
                              for q in a.choices.values()]
    examples = [ln.strip() for e in epilogs if e for ln in e.splitlines()
                if ln.strip().startswith("comap-gcs")]
    assert examples, f"comap-gcs {command} --help has no examples"
    for ex in examples:
        words = shlex.split(ex, comments=True)
        words = words[:next((i for i, w in enumerate(words) if w in (">", "|")), len(words))]
        assert words[:2] == ["comap-gcs", command], ex
        try:
            build_parser(command).parse_args(words[1:])
        except SystemExit as exc:  # pragma: no cover - the failure message says which
            raise AssertionError(f"example does not parse: {ex}") from exc
