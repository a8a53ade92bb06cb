"""ailgin-choices: list the paper's 56 choices, their gin bindings, defaults and sweep values.

  ailgin-choices                               # all choices, what each is, in 100 columns
  ailgin-choices --format=json --experiment=main   # or csv, markdown
  ailgin-choices --filter=C45 --filter=gp      # by name or C-number
  ailgin-choices --gin_files=launch/quickstart.gin --gin_bindings="regularizer='gp'"
                                               # plus the value each choice resolves to
"""
import csv
import io
import json
import sys
import textwrap
from typing import List, Optional, Sequence

from absl import app
from absl import flags

from ailgin import config, registry
from ailgin.commands import cli
from ailgin.run import runio

WIDTH = 100  # Of the table format's lines.
# The table's columns but the last (what the choice is): their widest, a longer value cut.
CAPS = {'C': 3, 'name': 30, 'default': 14, 'resolved': 14, 'active': 6}
MIN_WHAT = 36  # The narrowest what-it-is column beside them.

flags.DEFINE_enum('format', 'table', ['table', 'markdown', 'csv', 'json'], 'Output format: a table '
                  f'of {WIDTH} columns with what each choice is, or for machines and pages.')
flags.DEFINE_enum('experiment', None, list(registry.EXPERIMENTS),
                  "Show this sweep's value sets (default: all three in JSON, none in tables).")
flags.DEFINE_multi_string('filter', [], 'Keep choices whose name contains TEXT or whose C-number '
                          'is TEXT (e.g. C45 or 45); repeatable.')
FLAGS = flags.FLAGS


def matches(choice: registry.Choice, patterns: Sequence[str]) -> bool:
  if not patterns:
    return True
  for p in patterns:
    p = p.strip()
    num = p[1:] if p[:1] in 'cC' and p[1:].isdigit() else p
    if (num.isdigit() and int(num) == choice.cnum) or p.lower() in choice.name:
      return True
  return False


def rows(patterns: Sequence[str] = (), experiments: Sequence[str] = registry.EXPERIMENTS,
         resolved: Optional[dict] = None) -> List[dict]:
  """JSON-ready rows of the selected choices."""
  out = []
  for c in registry.CHOICES:
    if not matches(c, patterns):
      continue
    row = {'cnum': c.cnum, 'name': c.name, 'gin': ', '.join(c.gin), 'type': c.type.__name__,
           'default': runio.jsonable(c.default), 'condition': c.condition_str(),
           'values': {e: runio.jsonable(c.sweep_values(e)) for e in experiments},
           'description': c.description}
    per_parent = {e: runio.jsonable(v) for e, v in c.values.items() if isinstance(v, dict)
                  and e in experiments}
    if per_parent:
      row['values_by_parent'] = per_parent
      row['values_parent'] = c.parent
    if c.default_note:
      row['default_note'] = c.default_note
    if resolved is not None:
      row['resolved'] = runio.jsonable(resolved[c.name])
      row['active'] = registry.is_active(c, resolved)
    out.append(row)
  return out


def _fmt(v):
  if v is None:
    return '-'
  if isinstance(v, list):
    return '{' + ', '.join(_fmt(x) for x in v) + '}'
  return str(v)


def _cut(text: str, width: int) -> str:
  return text if len(text) <= width else text[:width - 1] + '…'


def _cells(r: dict, experiment: Optional[str]) -> dict:
  """A row's cells as text (the table's, CSV's and Markdown's)."""
  default = r['default'] if r['default'] is not None else f"({r.get('default_note', '')})"
  cells = {'C': f"C{r['cnum']}", 'name': r['name'], 'gin': r['gin'], 'default': _fmt(default),
           'condition': r['condition']}
  if experiment:
    cells[experiment] = _fmt(r['values'][experiment])
  if 'resolved' in r:
    cells.update(resolved=_fmt(r['resolved']), active='yes' if r['active'] else 'no')
  cells['description'] = r['description']
  return cells


def _table(data: List[dict], experiment: Optional[str]) -> str:
  """Lines of at most WIDTH columns: C, name, default (and the experiment's values, the resolved
  value) cut to CAPS, then what the choice is and when it applies, wrapped."""
  rows_ = [_cells(r, experiment) for r in data]
  headers = ['C', 'name', 'default'] + ([experiment] if experiment else [])
  headers += ['resolved', 'active'] if 'resolved' in rows_[0] else []
  widths = [min(CAPS.get(h, 22), max(len(h), *(len(r[h]) for r in rows_))) for h in headers]
  left = sum(widths) + 2 * len(widths)
  beside = WIDTH - left >= MIN_WHAT  # Else what it is goes on lines of its own, indented.
  indent = left if beside else 5
  fmt_line = lambda cells: ''.join(c.ljust(w) + '  ' for c, w in zip(cells, widths))
  lines = [fmt_line(headers) + ('what it is' if beside else ''), '-' * WIDTH]
  for r in rows_:
    what = r['description'] + ('' if r['condition'] == 'always' else f" (if {r['condition']})")
    wrapped = textwrap.wrap(what, WIDTH - indent, break_long_words=False,
                            break_on_hyphens=False) or ['']
    cells = fmt_line([_cut(r[h], w) for h, w in zip(headers, widths)])
    lines += [cells + wrapped[0]] if beside else [cells, ' ' * indent + wrapped[0]]
    lines += [' ' * indent + more for more in wrapped[1:]]
  return '\n'.join(line.rstrip() for line in lines)


def render(data: List[dict], fmt: str, experiment: Optional[str]) -> str:
  if fmt == 'json':
    return json.dumps(data, indent=2)
  if fmt == 'table':
    return _table(data, experiment)
  rows_ = [_cells(r, experiment) for r in data]
  if fmt == 'csv':
    out = io.StringIO()
    writer = csv.DictWriter(out, fieldnames=list(rows_[0]), lineterminator='\n')
    writer.writeheader()
    writer.writerows(rows_)
    return out.getvalue().rstrip('\n')
  headers = [h for h in rows_[0] if h != 'description']
  esc = lambda s: s.replace('|', '\\|')
  lines = ['| ' + ' | '.join(headers) + ' |', '|' + '---|' * len(headers)]
  lines += ['| ' + ' | '.join(esc(r[h]) for h in headers) + ' |' for r in rows_]
  return '\n'.join(lines)


def main(argv: Sequence[str]) -> None:
  if len(argv) > 1:
    raise app.UsageError(f'Unexpected arguments: {argv[1:]}')
  resolved = None
  if cli.GIN_FILES.value or cli.GIN_BINDINGS.value:
    try:
      resolved = config.parse(cli.GIN_FILES.value, cli.GIN_BINDINGS.value, finalize=False)
    except config.ConfigError as e:
      sys.exit(f'ailgin-choices: {e}')
  experiments = [FLAGS.experiment] if FLAGS.experiment else list(registry.EXPERIMENTS)
  data = rows(FLAGS.filter, experiments, resolved)
  if not data:
    sys.exit(f'ailgin-choices: no choice matches --filter={FLAGS.filter}; a filter is a C-number '
             '(C1-C56) or part of a choice name (ailgin-choices lists them all).')
  print(render(data, FLAGS.format, FLAGS.experiment))


def console_main() -> None:
  cli.run(main, __doc__, __name__, shared=('gin_files', 'gin_bindings'))


if __name__ == '__main__':
  console_main()
