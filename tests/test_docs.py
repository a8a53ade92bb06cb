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
spec = importlib.util.spec_from_file_location(
    'extension_points', os.path.join(config.REPO_ROOT, 'bench', 'extension_points.py'))
extension_points = importlib.util.module_from_spec(spec)
spec.loader.exec_module(extension_points)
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


DECIMAL = re.compile(r'(?<![\w.])[−+-]?\d+\.\d+(?![\w.])')


def _prose(text):
  """A page without its generated blocks and code blocks."""
  text = generate.BLOCK.sub('', text)
  return re.sub(r'```.*?```', '', text, flags=re.S)


def _decimals(text):
  return {m.replace('−', '-').lstrip('+') for m in DECIMAL.findall(text)}


def test_the_main_experiments_prose_quotes_only_figures_of_its_generated_tables():
  """Every decimal figure the findings page writes in its own words is one of its generated
  tables' (which docs/generate.py makes from the files): none typed by hand."""
  text = _read('docs/findings/main-gym.md')
  blocks = ''.join(m.group(3) for m in generate.BLOCK.finditer(text))
  typed = _decimals(_prose(text)) - _decimals(blocks)
  assert not typed, sorted(typed)


def test_the_figure_check_reads_prose_not_tables_or_code():
  page = ('A typed −0.078 and +0.5, not 1e-6 or v5.1.\n<!-- generated: x -->\n| 0.25 |\n'
          '<!-- end generated -->\n```bash\nrun --lr=0.3\n```\n')
  assert _decimals(_prose(page)) == {'-0.078', '0.5'}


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


def test_the_architecture_guide_names_files_that_exist():
  """Each extension point of docs/architecture.md names its files and its test, and each of them
  exists (a renamed or moved module fails here)."""
  points = extension_points.extension_points(_read('docs/architecture.md'))
  assert set(points) >= {'A reward function', 'A regularizer', 'An RL algorithm',
                         'A choice (C57)', 'An analysis statistic', 'A task'}
  missing = [(title, path) for title, (files, tests) in points.items()
             for path in files + tests if not os.path.exists(os.path.join(config.REPO_ROOT, path))]
  assert not missing
  assert all(tests for _, tests in points.values())
  assert points['An analysis statistic'][0] == ['ailgin/study/stages.py']
