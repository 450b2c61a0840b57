"""The user documentation holds together: the README stays short, every relative link resolves and
every documented ``limu-damping`` command line parses.

A link is ``[text](target)`` in README.md, CHANGELOG.md and docs/*.md, outside code blocks; a
target without a scheme must name a file or folder of the repository, and its ``#anchor`` (if any)
a heading of that Markdown file (GitHub's slugs).
"""
from __future__ import annotations

import argparse
import contextlib
import importlib
import io
import re
import shlex
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README_MAX_BYTES = 10_000
PAGES = sorted([ROOT / 'README.md', ROOT / 'CHANGELOG.md', *(ROOT / 'docs').glob('*.md')])

_LINK = re.compile(r'(?<!!)\[[^\]]*\]\(([^)\s]+)\)')
_FENCE = re.compile(r'^```.*?^```', re.S | re.M)
_INLINE_CODE = re.compile(r'`[^`\n]*`')


def _prose(text: str) -> str:
    """``text`` without fenced code blocks and inline code (links there are not links)."""
    return _INLINE_CODE.sub('', _FENCE.sub('', text))


def _slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r'[^\w\- ]', '', heading.strip().lower())
    return text.replace(' ', '-')


def _anchors(page: Path) -> set[str]:
    """The anchors of ``page``'s headings (a repeated heading gets -1, -2, ... as on GitHub)."""
    seen: dict[str, int] = {}
    out = set()
    for line in _FENCE.sub('', page.read_text(encoding='utf-8')).splitlines():
        m = re.match(r'#{1,6}\s+(.*)', line)
        if not m:
            continue
        slug = _slug(m.group(1))
        n = seen.get(slug, 0)
        seen[slug] = n + 1
        out.add(slug if n == 0 else f'{slug}-{n}')
    return out


def _relative_links(page: Path) -> list[str]:
    links = _LINK.findall(_prose(page.read_text(encoding='utf-8')))
    return [t for t in links if not re.match(r'[a-z][a-z0-9+.-]*:', t)]


def test_readme_is_at_most_10_kb():
    size = (ROOT / 'README.md').stat().st_size
    assert size <= README_MAX_BYTES, (f'README.md is {size} bytes (at most {README_MAX_BYTES}): '
                                      'move detail to docs/')


def test_the_pages_link_somewhere():
    assert _relative_links(ROOT / 'README.md'), 'README.md links no docs page'


@pytest.mark.parametrize('page', PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_resolves(page):
    broken = []
    for target in _relative_links(page):
        path, _, anchor = target.partition('#')
        dest = (page.parent / path).resolve() if path else page
        if not dest.exists():
            broken.append(f'{target}: no such file')
        elif anchor and dest.suffix == '.md' and anchor not in _anchors(dest):
            broken.append(f'{target}: no heading with that anchor in {dest.relative_to(ROOT)}')
    assert not broken, f'{page.relative_to(ROOT)}: ' + '; '.join(broken)


#: placeholders of a documented command line that stand for a number
_NUMBER_PLACEHOLDERS = {'N', 'HZ', 'S', 'SECONDS', 'R'}


def _command_lines(page: Path) -> list[str]:
    """The ``limu-damping SUB ARGS`` lines of ``page`` (code-block lines and inline code spans, a
    trailing ``# comment`` cut); a bare ``limu-damping SUB`` names the command and is left out, as
    is an error message (``limu-damping SUB: error: ...``)."""
    from limu_damping.cli.main import COMMANDS
    text = page.read_text(encoding='utf-8')
    spans = [line for block in _FENCE.findall(text) for line in block.splitlines()]
    spans += [s.strip('`') for s in _INLINE_CODE.findall(_FENCE.sub('', text))]
    pattern = re.compile(rf"limu-damping ((?:{'|'.join(COMMANDS)}) .*)")
    lines = []
    for span in spans:
        m = pattern.search(span)
        if m:
            lines.append(re.split(r'\s+#\s', m.group(1))[0].strip())
    return lines


def _parse(argv: list[str]) -> argparse.Namespace:
    """``argv`` (``SUB ARGS``) parsed by the sub-command's own arguments, as ``limu-damping`` does."""
    from limu_damping.cli.main import COMMANDS, MODULES
    assert argv[0] in COMMANDS, argv
    module = importlib.import_module(f'limu_damping.cli.commands.{MODULES.get(argv[0], argv[0])}')
    parser = argparse.ArgumentParser(prog=f'limu-damping {argv[0]}')
    module.add_arguments(parser)
    return parser.parse_args(argv[1:])


def _as_argv(line: str) -> list[str]:
    """A documented command line as argv: an optional ``[A | B]`` group as its first alternative,
    ``A|B`` as A, a number placeholder (``N``, ``HZ``, ...) as 1."""
    line = re.sub(r'\[([^\]]*)\]', lambda m: m.group(1).split(' | ')[0], line)
    argv = [tok.split('|')[0] for tok in shlex.split(line)]
    return ['1' if tok in _NUMBER_PLACEHOLDERS else tok for tok in argv if tok]


@pytest.mark.parametrize('page', PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_documented_command_line_parses(page):
    """Each ``limu-damping`` command line in the pages is accepted by the command's parser (no
    required option missing, no option that does not exist); nothing is run."""
    wrong = []
    for line in _command_lines(page):
        err = io.StringIO()
        try:
            with contextlib.redirect_stderr(err):
                _parse(_as_argv(line))
        except SystemExit:
            wrong.append(f'{line}: {err.getvalue().strip().splitlines()[-1]}')
    assert not wrong, f'{page.name}: ' + '; '.join(wrong)


def test_a_wrong_command_line_is_caught(tmp_path):
    page = tmp_path / 'page.md'
    page.write_text('Run `limu-damping evaluate out --reference-file ref.csv`, then\n```\n'
                    'limu-damping simulate --duration N --out b   # the bag\n'
                    'limu-damping import: error: imu.csv:4: not a number\n```\n'
                    'or `limu-damping campaign SPEC --out DIR [--workers N | --serial]`, '
                    'see `limu-damping process`.\n', encoding='utf-8')
    lines = _command_lines(page)
    assert lines == ['simulate --duration N --out b', 'evaluate out --reference-file ref.csv',
                     'campaign SPEC --out DIR [--workers N | --serial]']
    assert _as_argv(lines[2]) == ['campaign', 'SPEC', '--out', 'DIR', '--workers', '1']
    _parse(_as_argv(lines[0]))
    with pytest.raises(SystemExit), contextlib.redirect_stderr(io.StringIO()):
        _parse(_as_argv(lines[1]))                                # --json is required


def test_input_check_catalogue_names_every_fault():
    from limu_damping.core.input.health import FAULT_TEXT
    page = (ROOT / 'docs' / 'input_checks.md').read_text(encoding='utf-8')
    missing = [name for name in FAULT_TEXT if f'`{name}`' not in page]
    assert not missing, f'docs/input_checks.md does not list {missing}'


def test_a_broken_link_is_caught(tmp_path):
    page = tmp_path / 'page.md'
    (tmp_path / 'there.md').write_text('# A heading\n', encoding='utf-8')
    page.write_text('[ok](there.md#a-heading) [bad](nowhere.md) [anchor](there.md#nope) `[code](x.md)`\n',
                    encoding='utf-8')
    links = _relative_links(page)
    assert links == ['there.md#a-heading', 'nowhere.md', 'there.md#nope']
    assert 'a-heading' in _anchors(tmp_path / 'there.md')


def _module_keys() -> list[str]:
    """How docs/architecture.md names each module: ``core/stages.py``; a package by its folder."""
    keys = []
    for path in sorted((ROOT / 'limu_damping').rglob('*.py')):
        rel = path.relative_to(ROOT / 'limu_damping')
        if rel.name == '__init__.py':
            if rel.parent != Path('.'):
                keys.append(f'{rel.parent.as_posix()}/')
        else:
            keys.append(rel.as_posix())
    return keys


def test_architecture_lists_every_module_and_no_other():
    page = (ROOT / 'docs' / 'architecture.md').read_text(encoding='utf-8')
    modules = page[page.index('## Modules'):page.index('## Topics')]
    layers = '|'.join(sorted({k.split('/')[0] for k in _module_keys()}))
    listed = set(re.findall(rf'`((?:{layers})/(?:[a-z_]+/)*(?:[a-z_]+\.py)?)`', modules))
    missing = [k for k in _module_keys() if k not in listed]
    assert not missing, f'docs/architecture.md does not list {missing}'
    stale = sorted(k for k in listed if not (ROOT / 'limu_damping' / k).exists())
    assert not stale, f'docs/architecture.md lists modules that do not exist: {stale}'


def test_slug_rules():
    assert _slug('Replaying your own bag') == 'replaying-your-own-bag'
    assert _slug('Topics (defaults; all are parameters)') == 'topics-defaults-all-are-parameters'
    assert _slug('Two commands') == 'two-commands'


#: ``docs/algorithms.md, Section`` (several: ``A; B``) up to the closing bracket or sentence end
_ALGORITHMS_REF = re.compile(r'docs/algorithms\.md, ([^)\]:.]+)')


def test_every_algorithms_reference_names_a_section():
    """A docstring or comment that points into docs/algorithms.md names one of its ``##`` sections
    (each part of ``A; B``; a part in lower case, such as ``paper eqs 3-4``, is not a section)."""
    sections = set(re.findall(r'^## (.+?)\s*$', (ROOT / 'docs' / 'algorithms.md').read_text(encoding='utf-8'),
                              re.M))
    sources = sorted([*(ROOT / 'limu_damping').rglob('*.py'), *(ROOT / 'test').glob('*.py')])
    wrong = []
    for path in sources:
        if path == Path(__file__).resolve():
            continue
        # a reference may wrap onto the next line, in a docstring or a comment
        text = re.sub(r'\s*\n\s*(#\s*)?', ' ', path.read_text(encoding='utf-8'))
        for m in _ALGORITHMS_REF.finditer(text):
            parts = [p.strip() for p in m.group(1).split(';')]
            for k, part in enumerate(parts):
                if part not in sections and (k == 0 or not part[:1].islower()):
                    wrong.append(f'{path.relative_to(ROOT)}: {part!r}')
    assert not wrong, f'not a section of docs/algorithms.md: {wrong}'
