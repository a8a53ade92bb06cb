"""The report page of an analysis (report.md and report.html): a header, then each stage's
section (ailgin.study.stages), drawn through a ``Page``."""
import html
import math
import os
import re
from typing import Any, Callable, List

import pandas as pd

from ailgin.run import runio


def md_table(df: pd.DataFrame, columns: List[str], digits: int = 3) -> str:
  """``columns`` of ``df`` as a Markdown pipe table, floats to ``digits`` places."""
  def fmt(v):
    if isinstance(v, float):
      return '' if math.isnan(v) else f'{v:.{digits}f}'
    return str(v)
  lines = ['| ' + ' | '.join(columns) + ' |', '|' + '---|' * len(columns)]
  lines += ['| ' + ' | '.join(fmt(v) for v in row) + ' |'
            for row in df[columns].itertuples(index=False)]
  return '\n'.join(lines)


class Page:
  """The report being written into ``out``: the analysis it shows (``prep``, ``summary``) and its
  figures, drawn into ``out``/figures/ by the sections."""

  def __init__(self, out: str, prep: Any, summary: dict,
               progress: Callable[[str, int, int], None]):
    self.out, self.prep, self.summary, self.progress = out, prep, summary, progress
    self.fig_dir = os.path.join(out, 'figures')
    os.makedirs(self.fig_dir, exist_ok=True)

  def figure(self, name: str, alt: str, draw: Callable[..., None], *args: Any) -> str:
    """Draws ``draw(path, *args)`` as figures/``name``; returns its Markdown image line."""
    draw(os.path.join(self.fig_dir, name), *args)
    return f'![{alt}](figures/{name})'

  @staticmethod
  def slug(name: str) -> str:
    """``name`` as a file name's part."""
    return ''.join(ch if ch.isalnum() or ch in '-_' else '_' for ch in name)


def _sources(summary: dict) -> str:
  """The report's sentence on its results files, and on the runs that reruns replaced."""
  paths = summary['results']
  if paths is None:
    return ''
  paths = [paths] if isinstance(paths, str) else list(paths)
  text = ' Results: ' + ', '.join(f'`{p}`' for p in paths) + '.'
  if summary['reruns']:
    text += (f' With `--reruns`: {summary["replaced_by_reruns"]} runs of a file replaced by the '
             'runs of a later file with the same task, seed and choice values.')
  return text


def header(page: Page) -> List[str]:
  """The title and the paragraph on the runs, the score and the error bars."""
  summary, c = page.summary, page.summary['counts']
  return ['# ailgin analysis', '',
          f'Score: `{summary["score"]}` (normalized: 0 = random policy, 1 = expert). '
          f'{c["analysed"]} runs analysed of {c["runs"]}; {c["not_done"]} not done '
          f'({"excluded" if c["failed_treatment"] == "exclude" else "scored 0"}), '
          f'{c["unscored"]} without a normalized score. Tasks: {", ".join(page.prep.tasks)}. '
          f'Error bars: mean ± std over {summary["num_halves"]} random halves of each task\'s '
          f'runs; hatched bars: a value with fewer than {summary["min_runs"]} runs '
          '(`--min_runs`) on some task.' + _sources(summary), '']


def write(page: Page, sections: List[List[str]]) -> None:
  """Writes report.md and report.html of the header and ``sections`` into ``page.out``.
  figures/ ends up holding the report's figures only: a PNG of a previous analysis there that
  this report does not show (a pair no longer among the strongest, a choice now with one value)
  is removed."""
  text = '\n'.join(header(page) + [line for section in sections for line in section]) + '\n'
  shown = set(re.findall(r'\]\(figures/([^)]+)\)', text))
  for name in os.listdir(page.fig_dir):
    if name.endswith('.png') and name not in shown:
      os.remove(os.path.join(page.fig_dir, name))
  runio.atomic_write(os.path.join(page.out, 'report.md'), text)
  runio.atomic_write(os.path.join(page.out, 'report.html'), markdown_to_html(text))


def markdown_to_html(text: str) -> str:
  """The report's small Markdown subset (headings, images, pipe tables, paragraphs) as HTML."""
  body: List[str] = []
  table: List[str] = []

  def flush_table():
    if table:
      head, rows = table[0], table[2:]
      cells = lambda r, tag: ''.join(f'<{tag}>{html.escape(c.strip())}</{tag}>'
                                     for c in r.strip('|').split('|'))
      body.append('<table><tr>' + cells(head, 'th') + '</tr>'
                  + ''.join('<tr>' + cells(r, 'td') + '</tr>' for r in rows) + '</table>')
      table.clear()

  for line in text.splitlines():
    if line.startswith('|'):
      table.append(line)
      continue
    flush_table()
    if line.startswith('#'):
      level = len(line) - len(line.lstrip('#'))
      body.append(f'<h{level}>{html.escape(line[level:].strip())}</h{level}>')
    elif line.startswith('!['):
      alt, _, src = line[2:].partition('](')
      body.append(f'<p><img src="{html.escape(src.rstrip(")"))}" alt="{html.escape(alt)}"></p>')
    elif line.strip():
      body.append(f'<p>{html.escape(line).replace("`", "")}</p>')
  flush_table()
  style = ('body{font-family:sans-serif;max-width:1200px;margin:auto}img{max-width:100%}'
           'table{border-collapse:collapse;font-size:12px}'
           'td,th{border:1px solid #ccc;padding:2px 6px}')
  return ('<!DOCTYPE html><html><head><meta charset="utf-8"><title>ailgin analysis</title>'
          f'<style>{style}</style></head><body>\n' + '\n'.join(body) + '\n</body></html>\n')
