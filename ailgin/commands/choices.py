"""ailgin-choices: list the paper's 56 choices, their gin bindings, defaults and sweep values.

  ailgin-choices                               # readable table of all choices
  ailgin-choices --format=json --experiment=main
  ailgin-choices --filter=C45 --filter=gp      # by name or C-number
  ailgin-choices --gin_files=launch/quickstart.gin --gin_bindings="regularizer='gp'"
                                               # plus the value each choice resolves to
"""
import json
import sys
from typing import List, Optional, Sequence

from absl import app
from absl import flags

from ailgin import config, registry
from ailgin.commands import cli
from ailgin.run import runio

flags.DEFINE_enum('format', 'table', ['table', 'markdown', 'json'], 'Output format.')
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
      row['active'] = config.is_active(c, resolved)
    out.append(row)
  return out


def _fmt(v):
  if v is None:
    return '-'
  if isinstance(v, list):
    return '{' + ', '.join(_fmt(x) for x in v) + '}'
  return str(v)


def render(data: List[dict], fmt: str, experiment: Optional[str]) -> str:
  if fmt == 'json':
    return json.dumps(data, indent=2)
  headers = ['C', 'name', 'gin', 'default', 'condition']
  if experiment:
    headers.append(experiment)
  if data and 'resolved' in data[0]:
    headers += ['resolved', 'active']
  table = []
  for r in data:
    default = r['default'] if r['default'] is not None else f"({r.get('default_note', '')})"
    line = [f"C{r['cnum']}", r['name'], r['gin'], _fmt(default), r['condition']]
    if experiment:
      line.append(_fmt(r['values'][experiment]))
    if 'resolved' in r:
      line += [_fmt(r['resolved']), 'yes' if r['active'] else 'no']
    table.append(line)
  if fmt == 'markdown':
    esc = lambda s: s.replace('|', '\\|')
    lines = ['| ' + ' | '.join(headers) + ' |', '|' + '---|' * len(headers)]
    lines += ['| ' + ' | '.join(esc(x) for x in line) + ' |' for line in table]
    return '\n'.join(lines)
  widths = [max(len(h), *(len(line[i]) for line in table)) if table else len(h)
            for i, h in enumerate(headers)]
  fmt_line = lambda cells: '  '.join(c.ljust(w) for c, w in zip(cells, widths)).rstrip()
  return '\n'.join([fmt_line(headers), fmt_line(['-' * w for w in widths])] +
                   [fmt_line(line) for line in table])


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
