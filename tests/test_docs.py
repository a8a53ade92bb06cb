"""The documentation against what it documents: generated tables against the result files and
the registry, links against the files and headings they name, the README's test command
against CI's."""
import importlib.util
import os
import re

from ailgin import config

spec = importlib.util.spec_from_file_location(
    'generate', os.path.join(config.REPO_ROOT, 'docs', 'generate.py'))
generate = importlib.util.module_from_spec(spec)
spec.loader.exec_module(generate)
LINK = re.compile(r'\[[^\]]*\]\(([^)\s]+)\)')


def _read(page):
  with open(os.path.join(config.REPO_ROOT, page)) as f:
    return f.read()


def anchors(text):
  """The heading anchors a repository host gives a Markdown page (GitHub's rule)."""
  out = set()
  for title in re.findall(r'^#+ (.+)$', text, re.M):
    slug = re.sub(r'[^\w\- ]', '', title.strip().lower()).replace(' ', '-')
    out.add(slug)
  return out


def test_every_generated_table_matches_its_files():
  assert generate.stale() == []


def test_a_stale_table_is_found(tmp_path):
  text = _read('docs/findings/obs-normalization.md')
  changed = text.replace('| fixed | 0.91 / 0.88 / 0.93 |', '| fixed | 0.91 / 0.88 / 0.94 |')
  assert changed != text and generate.render(changed, 'page') == text


def test_every_link_resolves():
  bad = []
  for page in generate.PAGES:
    text = _read(page)
    for target in LINK.findall(text):
      if target.startswith(('http://', 'https://', 'mailto:')):
        continue
      path, _, anchor = target.partition('#')
      file = os.path.normpath(os.path.join(os.path.dirname(page), path)) if path else page
      if not os.path.exists(os.path.join(config.REPO_ROOT, file)):
        bad.append(f'{page}: {target} (no file {file})')
      elif anchor and file.endswith('.md') and anchor not in anchors(_read(file)):
        bad.append(f'{page}: {target} (no heading #{anchor} in {file})')
  assert not bad, '\n'.join(bad)


def test_the_readme_is_short_and_its_test_command_is_ci_s():
  readme = _read('README.md')
  assert len(readme.splitlines()) <= 200
  assert 'python -m pytest -q tests' in readme
  ci = _read('.ci/run')
  assert 'python3 -m pytest -q tests' in ci
  for check in ('ruff check .', 'mypy ailgin'):
    assert f'python -m {check}' in readme and f'python3 -m {check}' in ci, check
