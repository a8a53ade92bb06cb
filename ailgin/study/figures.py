"""The figures of an analysis (PNG, in the paper's style), which ailgin.study.report shows."""
import math
import os
from typing import Any, Sequence

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # pylint: disable=wrong-import-position
import numpy as np  # pylint: disable=wrong-import-position
import pandas as pd  # pylint: disable=wrong-import-position

from ailgin.study.curves import Curves  # pylint: disable=wrong-import-position

PANEL_W, PANEL_H = 2.4, 2.2
COLORS = plt.get_cmap('tab10').colors  # type: ignore[attr-defined]


def _color(i):
  return COLORS[i % len(COLORS)]


def _bars(ax, heights, errors, few, title, expert_line):
  """Bars in the values' colors (the figure's legend names them), hatched where ``few``."""
  x = np.arange(len(heights))
  bars = ax.bar(x, np.nan_to_num(heights), yerr=None if errors is None else np.nan_to_num(errors),
                color=[_color(i) for i in x], capsize=2)
  for bar, flag in zip(bars, few):
    if flag:
      bar.set_hatch('//')
  if expert_line:
    ax.axhline(1.0, color='k', linestyle='--', linewidth=0.8)
  ax.set_title(title, fontsize=8)
  ax.set_xticks([])
  ax.tick_params(axis='y', labelsize=7)


def _legend(fig, labels, title):
  handles = [matplotlib.patches.Patch(color=_color(i), label=str(v)) for i, v in enumerate(labels)]
  fig.legend(handles=handles, title=title, loc='upper right', fontsize=7, title_fontsize=8)


def _legend_beside(ax, title):
  """The legend of ``ax``'s labelled lines, to the right of it (``_save`` keeps it in the file)."""
  ax.legend(fontsize=6, title=title, title_fontsize=6, loc='upper left', bbox_to_anchor=(1.02, 1.0))


def _grid(num_panels, cols=5, xlabels=False):
  """A figure of ``num_panels`` panels wrapped in rows of ``cols`` (flat list of axes), with
  room below for x tick labels and an axis label where ``xlabels``."""
  cols = max(1, min(cols, num_panels))
  rows = max(1, math.ceil(num_panels / cols))
  width, below = PANEL_W * cols + 1.5, 0.5 if xlabels else 0.1
  height = PANEL_H * rows + 0.5 + below
  fig, axes = plt.subplots(rows, cols, figsize=(width, height), squeeze=False)
  fig.subplots_adjust(left=0.5 / width, right=1 - 1.5 / width, top=1 - 0.5 / height,
                      bottom=below / height, wspace=0.25, hspace=0.5 if xlabels else 0.35)
  flat = list(axes.ravel())
  for ax in flat[num_panels:]:
    ax.axis('off')
  return fig, flat[:num_panels]


def _same_ylim(axes, tops, lows=()):
  """One y range for ``axes``: from 0 (or the lowest bar: scores are not clipped) to above the
  highest bar and the expert line."""
  top = max([1.05] + [t for t in tops if np.isfinite(t)])
  low = min([0.0] + [v for v in lows if np.isfinite(v)])
  for ax in axes:
    ax.set_ylim(low * 1.05, top * 1.05)


def _save(fig, path):
  tmp = path + '.tmp.png'
  fig.savefig(tmp, dpi=90, bbox_inches='tight')  # Legends beside the axes included.
  plt.close(fig)
  os.replace(tmp, path)


def _percentile_bars(ax, cell, title):
  """p95_mean bars with p95_std error bars of ``cell`` (rows in value order); (top, bottom)."""
  mean, std = cell['p95_mean'].to_numpy(float), cell['p95_std'].to_numpy(float)
  _bars(ax, mean, std, cell['few_runs'].fillna(True).to_numpy(bool), title, True)
  if not np.isfinite(mean).any():
    return np.nan, np.nan
  return np.nanmax(mean + np.nan_to_num(std)), np.nanmin(mean - np.nan_to_num(std))


def choice_figure(path: str, choice: str, values: Sequence[Any], percentiles: pd.DataFrame,
                  top5: pd.DataFrame, groups: Sequence[str], tasks: Sequence[str],
                  cols: int = 5) -> None:
  """Conditional 95th percentile (mean of the halves, std error bars) per group and task, then
  the top-5% ratio per task (dashed line: 1 = expert, resp. no over-representation)."""
  p_panels = list(groups) + list(tasks)
  p_rows = math.ceil(len(p_panels) / cols)
  fig, axes = _grid(p_rows * cols + len(tasks), cols)
  p = percentiles[percentiles['choice'] == choice]
  order = list(values)
  ranges = [_percentile_bars(ax, p[p['group'] == g].set_index('value').reindex(order), f'p95 {g}')
            for ax, g in zip(axes, p_panels)]
  for ax in axes[len(p_panels):p_rows * cols]:
    ax.axis('off')
  _same_ylim(axes[:len(p_panels)], *zip(*ranges))
  t = top5[top5['choice'] == choice]
  ratio_axes, tops = axes[p_rows * cols:], []
  for ax, task in zip(ratio_axes, tasks):
    ratio = t[t['task'] == task].set_index('value').reindex(order)['top5_ratio'].to_numpy(float)
    _bars(ax, ratio, None, [False] * len(values), f'top 5% ratio {task}', True)
    tops.append(np.nanmax(ratio) if np.isfinite(ratio).any() else np.nan)
  _same_ylim(ratio_axes, tops)
  _legend(fig, values, choice)
  _save(fig, path)


def interaction_figure(path: str, table: pd.DataFrame, choice_a: str, choice_b: str,
                       values_a: Sequence[Any], values_b: Sequence[Any],
                       groups: Sequence[str]) -> None:
  """One panel per (group, value of A); bars: values of B."""
  fig, axes = _grid(len(groups) * len(values_a), len(values_a))
  ranges = []
  for r, g in enumerate(groups):
    sub = table[(table['choice_a'] == choice_a) & (table['choice_b'] == choice_b)
                & (table['group'] == g)]
    for c, va in enumerate(values_a):
      cell = sub[sub['value_a'] == va].set_index('value_b').reindex(values_b)
      ranges.append(_percentile_bars(axes[r * len(values_a) + c], cell, f'{g}: {choice_a}={va}'))
  _same_ylim(axes, *zip(*ranges))
  _legend(fig, values_b, choice_b)
  _save(fig, path)


def curves_figure(path: str, curves: Curves) -> None:
  tasks = sorted(curves)
  fig, axes = _grid(len(tasks), xlabels=True)
  for ax, task in zip(axes, tasks):
    for cid, score, curve in curves[task]:
      ax.plot(np.arange(1, len(curve) + 1), curve, marker='.', label=f'config {cid} ({score:.2f})')
    ax.axhline(1.0, color='k', linestyle='--', linewidth=0.8)
    ax.set_title(task, fontsize=8)
    ax.set_xlabel('evaluation', fontsize=7)
    ax.legend(fontsize=5)
  axes[0].set_ylabel('normalized return', fontsize=8)
  _save(fig, path)


def best_variant_figure(path: str, best: pd.DataFrame, choice: str,
                        variants: Sequence[str] = ()) -> None:
  """Per task: the mean normalized curve of each value's best variant, against env steps where
  the results have them (else the evaluation index), labelled with the variant's values."""
  curve_cols = [c for c in best.columns if c.startswith('norm_eval_')]
  step_cols = [f'step_{i}' for i in range(len(curve_cols))]
  by_steps = all(c in best.columns for c in step_cols) and best[step_cols].notna().all().all()
  tasks = sorted(best['task'].unique())
  fig, axes = plt.subplots(1, len(tasks), figsize=(4.5 * len(tasks) + 2, 3.2), squeeze=False)
  for ax, task in zip(axes[0], tasks):
    for i, (_, row) in enumerate(best[best['task'] == task].iterrows()):
      curve = row[curve_cols].to_numpy(float)
      x = row[step_cols].to_numpy(float) / 1000 if by_steps else np.arange(1, len(curve) + 1)
      at = ', '.join(str(row[v]) for v in variants)
      ax.plot(x, curve, color=_color(i), marker='.',
              label=f'{row[choice]} ({at})' if variants else str(row[choice]))
    ax.axhline(1.0, color='k', linestyle='--', linewidth=0.8)
    ax.set_title(task, fontsize=8)
    ax.set_xlabel('env steps (thousands)' if by_steps else 'evaluation', fontsize=7)
    ax.tick_params(labelsize=7)
    _legend_beside(ax, f'{choice} ({", ".join(variants)})' if variants else choice)
  axes[0][0].set_ylabel('normalized return', fontsize=8)
  fig.tight_layout()
  _save(fig, path)


def cells_figure(path: str, cells: pd.DataFrame, choices: Sequence[str]) -> None:
  """Per task: the mean normalized return (top) and training-episode length (bottom) of every
  cell against env steps (the evaluation index where the results lack them), one line per cell:
  a colour per value of the first choices, a line style per value of the last (of a single
  choice, a colour and a line style per value)."""
  tasks = sorted(cells['task'].unique())
  fig, axes = plt.subplots(2, len(tasks), figsize=(4.5 * len(tasks) + 2, 6), squeeze=False)
  by_steps = cells['env_steps'].notna().all()
  x_name = 'env_steps' if by_steps else 'eval_index'
  head = list(choices[:-1]) or list(choices)
  last = choices[-1]
  colours = {k: _color(i) for i, k in enumerate(sorted(
      {tuple(r) for r in cells[head].itertuples(index=False)}))}
  styles = {v: s for v, s in zip(sorted(cells[last].unique()), ('-', '--', ':', '-.') * 4)}
  for j, task in enumerate(tasks):
    sub = cells[cells['task'] == task]
    for key, cell in sub.groupby(list(choices), sort=True):
      key = key if isinstance(key, tuple) else (key,)
      x = cell[x_name] / 1000 if by_steps else cell[x_name] + 1
      for row, column in enumerate(('normalized_return', 'episode_length')):
        axes[row][j].plot(x, cell[column], color=colours[tuple(key[:len(head)])],
                          linestyle=styles[key[-1]], marker='.',
                          label=', '.join(str(k) for k in key))
    axes[0][j].axhline(1.0, color='k', linestyle='--', linewidth=0.8)
    axes[0][j].set_title(task, fontsize=8)
    axes[1][j].set_xlabel('env steps (thousands)' if by_steps else 'evaluation', fontsize=7)
  axes[0][0].set_ylabel('normalized return', fontsize=8)
  axes[1][0].set_ylabel('training-episode length', fontsize=8)
  _legend_beside(axes[0][-1], ', '.join(choices))
  fig.tight_layout()
  _save(fig, path)


def importance_figure(path: str, importance: pd.DataFrame) -> None:
  labels = list(importance['choice'])
  fig, ax = plt.subplots(figsize=(6, 0.18 * len(labels) + 1))
  y = np.arange(len(labels))[::-1]
  ax.barh(y, importance['importance'].to_numpy(float), color=_color(0))
  ax.set_yticks(y)
  ax.set_yticklabels(labels, fontsize=6)
  ax.set_xlabel('max - min of the 95th percentile over values (all tasks)', fontsize=8)
  fig.tight_layout()
  _save(fig, path)


def budget_figure(path: str, budget: pd.DataFrame, choices: Sequence[str],
                  group: str = 'all') -> None:
  fig, axes = _grid(len(choices), xlabels=True)
  for ax, choice in zip(axes, choices):
    sub = budget[(budget['choice'] == choice) & (budget['group'] == group)]
    for value, g in sub.groupby('value', sort=False):
      ax.plot(g['k'], g['expected_best'], marker='.', label=str(value))
    ax.set_xscale('log', base=2)
    ax.axhline(1.0, color='k', linestyle='--', linewidth=0.8)
    ax.set_title(choice, fontsize=8)
    ax.set_xlabel('configurations k', fontsize=7)
    ax.legend(fontsize=5)
  axes[0].set_ylabel(f'expected best ({group})', fontsize=8)
  _save(fig, path)
