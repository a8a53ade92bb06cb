"""A run directory's HTML page (``report.html``): its result, its evaluation curve, its videos
(``videos/``, written by ailgin-render) and links to its config and logs. Everything on it is
read from the run's own files, so it can be rewritten at any time."""
import html
import json
import logging
import os
from typing import List

from ailgin.run import metrics, runio

VIDEO_DIR = 'videos'
PAGE = 'report.html'
FILES = ('operative_config.gin', 'config.gin', 'result.json', 'eval.csv', 'train.csv',
         'command.txt')


def videos(workdir: str) -> List[str]:
  """The run's videos, relative to its directory, in name order."""
  folder = os.path.join(workdir, VIDEO_DIR)
  if not os.path.isdir(folder):
    return []
  return [os.path.join(VIDEO_DIR, name) for name in sorted(os.listdir(folder))
          if name.endswith(('.mp4', '.gif')) and not name.startswith(runio.TMP_PREFIX)]


def _curve(workdir: str, rows: List[dict]) -> str:
  """Draws the evaluation curve to figures/eval.png; returns its relative path."""
  import matplotlib  # pylint: disable=import-outside-toplevel
  matplotlib.use('Agg')
  logging.getLogger('matplotlib').setLevel(logging.WARNING)  # Its font manager's INFO lines.
  from matplotlib import pyplot as plt  # pylint: disable=import-outside-toplevel
  key = 'normalized_return' if all(r.get('normalized_return') is not None for r in rows) \
      else 'return'
  fig, ax = plt.subplots(figsize=(6, 3.2))
  ax.plot([r['step'] for r in rows], [r[key] for r in rows], marker='o', ms=3)
  ax.set_xlabel('env steps')
  ax.set_ylabel(key.replace('_', ' '))
  ax.grid(alpha=0.3)
  fig.tight_layout()
  relative = os.path.join('figures', 'eval.png')
  with runio.atomic_path(os.path.join(workdir, relative), '.png') as tmp:
    fig.savefig(tmp, dpi=100, format='png')
  plt.close(fig)
  return relative


def write(workdir: str) -> str:
  """Writes ``workdir``/report.html from the run's files; returns its path."""
  esc = html.escape
  title = os.path.basename(os.path.abspath(workdir))
  body = [f'<h1>{esc(title)}</h1>']
  result_path = os.path.join(workdir, 'result.json')
  if os.path.exists(result_path):
    with open(result_path) as f:
      result = json.load(f)
    cells = ''.join(f'<tr><th>{esc(str(k))}</th><td>{esc(str(v))}</td></tr>'
                    for k, v in result.items() if not isinstance(v, (list, dict)))
    body.append(f'<h2>Result</h2><table>{cells}</table>')
  else:
    body.append('<p>The run has not finished (no result.json).</p>')
  rows = metrics.MetricsWriter(workdir).read('eval')
  if rows:
    body.append(f'<h2>Evaluations</h2><p><img src="{esc(_curve(workdir, rows))}" '
                'alt="evaluation curve"></p>')
  clips = videos(workdir)
  if clips:
    body.append('<h2>Videos</h2>')
  for clip in clips:
    tag = (f'<video controls loop src="{esc(clip)}"></video>' if clip.endswith('.mp4')
           else f'<img src="{esc(clip)}" alt="{esc(clip)}">')
    body.append(f'<p>{tag}<br><a href="{esc(clip)}">{esc(clip)}</a></p>')
  links = [f'<li><a href="{esc(name)}">{esc(name)}</a></li>' for name in FILES
           if os.path.exists(os.path.join(workdir, name))]
  body.append(f'<h2>Files</h2><ul>{"".join(links)}</ul>')
  style = ('body{font-family:sans-serif;max-width:60em;margin:2em auto}video,img{max-width:100%}'
           'th{text-align:left;padding-right:1em}')
  path = os.path.join(workdir, PAGE)
  runio.atomic_write(path, f'<!DOCTYPE html><html><head><meta charset="utf-8"><title>'
                     f'{esc(title)}</title><style>{style}</style></head><body>\n'
                     + '\n'.join(body) + '\n</body></html>\n')
  return path
