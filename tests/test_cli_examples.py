"""Every command line that a job's docstring (its ``--help`` epilog), the README or docs/
shows parses with that job's own parser: flags, CONFIG and ``key=value`` overrides in the
documented order."""

from __future__ import annotations

import importlib
import re
import shlex
from pathlib import Path

import pytest

from vlink.cli import JOBS
from vlink.jobs import JobParser


class _Parsed(Exception):
    """Raised right after a job's arguments parsed, so that nothing else runs."""


ROOT = Path(__file__).resolve().parent.parent
DOCS = [ROOT / "README.md", ROOT / "models" / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def _examples(job: str) -> list[list[str]]:
    """The argv of each line of the job's docstring and of the docs' code that runs it."""
    texts = [importlib.import_module(JOBS[job][0]).__doc__ or ""]
    texts += [p.read_text() for p in DOCS]
    start = re.compile(rf"^\s*(\$ )?(\.venv/bin/)?vlink {re.escape(job)}( |$)")
    out = []
    for text in texts:
        for line in text.replace("\\\n", " ").splitlines():  # continued lines joined
            if start.match(line):
                words = shlex.split(line.replace("$ ", "", 1), comments=True)
                out.append(words[words.index(job) + 1 :])
    return out


@pytest.mark.parametrize("job", sorted(JOBS))
def test_every_documented_command_line_parses(job: str, monkeypatch, capsys) -> None:
    examples = _examples(job)
    assert examples, f"vlink {job}'s docstring shows no command line"
    real = JobParser.parse_args

    def parse_then_stop(self, args=None, namespace=None):
        raise _Parsed(real(self, args, namespace))

    monkeypatch.setattr(JobParser, "parse_args", parse_then_stop)
    main = importlib.import_module(JOBS[job][0]).main
    for argv in examples:
        try:
            main(argv)
        except _Parsed:
            continue
        except SystemExit:
            pytest.fail(f"vlink {shlex.join([job, *argv])}: {capsys.readouterr().err.strip()}")
        pytest.fail(f"vlink {shlex.join([job, *argv])} did not parse through JobParser")
