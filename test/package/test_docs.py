"""The README and doc/ cannot rot: links, anchors and repository paths exist; every page has a
table of contents."""

from __future__ import annotations

import pathlib
import re

import pytest
from conftest import REPO_ROOT

PAGES = [REPO_ROOT / 'README.md', *sorted((REPO_ROOT / 'doc').glob('*.md'))]
LINK = re.compile(r'!?\[[^\]]*\]\(([^)\s]+)\)')
CODE_SPAN = re.compile(r'`([^`\n]+)`')
#: Top-level entries of the repository that a code span can name.
ROOTS = ('stable_vf_ros/', 'stable_vf_ros_interfaces/', 'test/', 'doc/', 'config/', '.ci/')
#: Sub-packages named relative to stable_vf_ros/ (``core/elm.py``).
PACKAGE_DIRS = ('core/', 'recordings/', 'sim/', 'trainer/', 'runtime/', 'ros/')


def _name(page: pathlib.Path) -> str:
    return str(page.relative_to(REPO_ROOT))


def _outside_fences(text: str) -> str:
    return re.sub(r'^```.*?^```', '', text, flags=re.MULTILINE | re.DOTALL)


def anchors(page: pathlib.Path) -> set[str]:
    """GitHub's anchors of the page's headings (lower case, punctuation dropped, '-' for ' ')."""
    found: set[str] = set()
    for heading in re.findall(r'^#{1,6} (.+)$', _outside_fences(page.read_text()),
                              flags=re.MULTILINE):
        slug = re.sub(r'[^\w\- ]', '', heading.strip().lower()).replace(' ', '-')
        candidate, n = slug, 0
        while candidate in found:
            n += 1
            candidate = f'{slug}-{n}'
        found.add(candidate)
    return found


@pytest.mark.parametrize('page', PAGES, ids=_name)
def test_every_relative_link_and_anchor_exists(page: pathlib.Path) -> None:
    for target in LINK.findall(_outside_fences(page.read_text())):
        if re.match(r'^[a-z]+:', target):
            continue  # http(s), mailto
        path_text, _, anchor = target.partition('#')
        path = (page.parent / path_text).resolve() if path_text else page
        assert path.exists(), f'{_name(page)}: link to {target}: no such file'
        if anchor:
            assert path.suffix == '.md', f'{_name(page)}: anchor into {path_text}'
            assert anchor in anchors(path), (
                f'{_name(page)}: link to {target}: {_name(path)} has no heading #{anchor}')


def _repository_paths(text: str) -> set[str]:
    paths = set()
    for span in CODE_SPAN.findall(text):
        for word in span.split():
            word = word.strip('(),;:\'"').split('::')[0]
            word = re.sub(r'\.py:\w+$', '.py', word)  # module:function
            if word.startswith(PACKAGE_DIRS) and '/' in word:
                word = 'stable_vf_ros/' + word
            if word.startswith(ROOTS) and not word.endswith('/<executable>') and '<' not in word:
                paths.add(word.rstrip('.'))
    return paths


@pytest.mark.parametrize('page', PAGES, ids=_name)
def test_every_repository_path_the_page_names_exists(page: pathlib.Path) -> None:
    missing = []
    for path in sorted(_repository_paths(page.read_text())):
        if '*' in path:
            if not list(REPO_ROOT.glob(path)):
                missing.append(path)
        elif not any((REPO_ROOT / candidate).exists() for candidate in (
                path, *(path + suffix for suffix in ('.action', '.srv', '.msg')),  # interfaces
                re.sub(r'\.\w+$', '.py', path))):  # module.function
            missing.append(path)
    assert not missing, f'{_name(page)} names paths that do not exist: {missing}'


@pytest.mark.parametrize('page', PAGES[1:], ids=_name)
def test_every_page_has_its_table_of_contents(page: pathlib.Path) -> None:
    """The first list of the page links each of its ## sections."""
    text = _outside_fences(page.read_text())
    sections = [re.sub(r'[^\w\- ]', '', heading.strip().lower()).replace(' ', '-')
                for heading in re.findall(r'^## (.+)$', text, flags=re.MULTILINE)]
    first_section = text.index('\n## ') if '\n## ' in text else len(text)
    toc = set(re.findall(r'\]\(#([^)]+)\)', text[:first_section]))
    missing = [section for section in sections if section not in toc]
    assert not missing, f'{_name(page)}: the table of contents lacks {missing}'
