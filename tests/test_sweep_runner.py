import concurrent.futures
import contextlib
import csv
import dataclasses
import io
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time

import pandas as pd
import pytest

from ailgin import config
from ailgin.run import checkpoints, metrics, runio
from ailgin.study import (executors, exports, monitor, pipeline, processes, results,
                          runner as sweep_runner,
                          store, sweeps)
from helpers import runs_started_by

SMOKE = os.path.join(config.REPO_ROOT, 'launch', 'sweeps', 'smoke.toml')


def _done_lines(workdir):
  counts = {}
  for rid in os.listdir(os.path.join(workdir, 'runs')):
    with open(os.path.join(workdir, 'runs', rid, 'log.txt')) as f:
      counts[rid] = sum(line.startswith('done: ') for line in f)
  return counts


def test_interrupted_sweep_finishes_every_run_exactly_once_and_exports(tmp_path):
  sweep = sweeps.load(SMOKE)
  workdir = str(tmp_path / 'sweep')
  # A driver stopped after its first run: re-running the command finishes the rest.
  rows = sweep_runner.run_sweep(sweep, workdir, workers=1, max_runs=1)
  assert [r['status'] for r in rows] == ['done']
  rows = sweep_runner.run_sweep(sweep, workdir, workers=2)
  assert [r['status'] for r in rows] == ['done'] * 3
  assert _done_lines(workdir) == {sweep_runner.run_id(k, 'quickstart', 0): 1 for k in range(3)}
  for rid in _done_lines(workdir):  # One core each (the default --cores_per_run=1).
    with open(os.path.join(workdir, 'runs', rid, 'log.txt')) as f:
      assert '[ailgin-sweep] pinned to cores [' in f.read()
  rows = sweep_runner.run_sweep(sweep, workdir, workers=2)  # Nothing left to run.
  assert _done_lines(workdir) == {sweep_runner.run_id(k, 'quickstart', 0): 1 for k in range(3)}
  attempts = store.Index(workdir).attempt_rows()  # One each, where and how it ran.
  assert sorted(a['run_id'] for a in attempts) == sorted(_done_lines(workdir))
  assert {(a['host'], a['outcome']) for a in attempts} == {(socket.gethostname(), 'done')}
  assert all(a['started'] <= a['ended'] for a in attempts)

  out = tmp_path / 'study' / 'results.csv'  # A directory that does not exist yet.
  exports.export(rows, str(out))
  table = list(csv.DictReader(open(out)))
  assert len(table) == 3 and {'run_id', 'config_id', 'task', 'seed', 'eval_0', 'norm_eval_0',
                              'ep_len_0', 'step_0', 'avg', 'final', 'status'} <= set(table[0])
  assert all(float(row['ep_len_0']) > 0 for row in table)
  for row, k in zip(table, range(3)):
    sampled = sweeps.sample(sweep, k)
    assert row['direct_rl_algorithm'] == sampled['direct_rl_algorithm']
    assert (row['sac_learning_rate'] != '') == ('sac_learning_rate' in sampled)
    choices = json.load(open(os.path.join(workdir, 'runs', row['run_id'], 'choices.json')))
    assert choices['C8']['value'] == sampled['direct_rl_algorithm']
  exports.export(rows, str(tmp_path / 'results.parquet'))
  parquet = results.read_results(str(tmp_path / 'results.parquet'))
  pd.testing.assert_frame_equal(parquet, results.read_results(str(out)))
  # The export is the analysis input: the tables come out of it without figures.
  tables, summary = pipeline.run(str(out), str(tmp_path / 'analysis'),
                                 pipeline.Options(num_halves=2, bootstrap_reps=10, figures=False))
  assert summary['counts']['analysed'] == 3 and summary['tasks'] == ['quickstart']
  assert set(tables.percentiles['choice']) == set(results.choice_columns(parquet))


@pytest.mark.skipif(not sys.platform.startswith('linux'), reason='PR_SET_PDEATHSIG is Linux')
def test_a_killed_driver_takes_its_runs_with_it_and_a_restart_finishes_them(tmp_path):
  workdir = tmp_path / 'sweep'
  driver = subprocess.Popen([sys.executable, '-m', 'ailgin.commands.sweep', f'--sweep={SMOKE}',
                             f'--workdir={workdir}', '--workers=1'], cwd=config.REPO_ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
  deadline = time.time() + 120
  while not runs_started_by(driver.pid) and time.time() < deadline:
    time.sleep(0.2)
  assert runs_started_by(driver.pid), 'no run started'
  driver.kill()
  driver.wait()
  deadline = time.time() + 10  # A run takes longer: only the signal stops it this soon.
  while runs_started_by(driver.pid) and time.time() < deadline:
    time.sleep(0.2)
  assert not runs_started_by(driver.pid)  # SIGTERM reached the orphaned run.
  rows = sweep_runner.run_sweep(sweeps.load(SMOKE), str(workdir), workers=2)
  assert [r['status'] for r in rows] == ['done'] * 3
  assert _done_lines(str(workdir)) == {sweep_runner.run_id(k, 'quickstart', 0): 1 for k in range(3)}


def _mixed_sweep(tmp_path, batch_sizes):
  """The smoke sweep as a grid over ``batch_sizes`` (1000: more than its replay of twice 400 env
  steps holds); its path."""
  path = tmp_path / 'mixed.toml'
  path.write_text(open(SMOKE).read().replace('num_configs = 3\n', 'grid = ["batch_size"]\n')
                  .replace('[bindings]', f'[values]\nbatch_size = {batch_sizes}\n[bindings]'))
  return str(path)


def test_a_failing_run_is_recorded_and_does_not_stop_the_sweep(tmp_path):
  # Configuration 0 binds a minibatch larger than its replay can ever hold (a value the sweep
  # accepts, whose run exits with a configuration error), configuration 1 a real one.
  sweep = sweeps.load(_mixed_sweep(tmp_path, [1000, 64]))
  assert [sweeps.sample(sweep, k)['batch_size'] for k in range(2)] == [1000, 64]
  rows = sweep_runner.run_sweep(sweep, str(tmp_path / 'sweep'), workers=2)
  assert [r['status'] for r in rows] == ['failed', 'done']
  assert 'batch_size 1000' in rows[0]['error'] and 'ailgin-train' in rows[0]['error']
  assert monitor.summary(rows) == 'done: 1, failed: 1'


def test_ray_backend_runs_the_smoke_sweep(tmp_path, capsys):
  ray = pytest.importorskip('ray')
  workdir = str(tmp_path / 'sweep')
  executor = lambda index: executors.RayExecutor(index, num_cpus=2)
  rows = sweep_runner.run_sweep(sweeps.load(SMOKE), workdir, executor=executor)
  assert not ray.is_initialized()  # The executor shuts Ray down.
  assert [r['status'] for r in rows] == ['done'] * 3
  assert _done_lines(workdir) == {sweep_runner.run_id(k, 'quickstart', 0): 1 for k in range(3)}
  # A failed run's error is its own line, not Ray's traceback.
  rows = sweep_runner.run_sweep(sweeps.load(_mixed_sweep(tmp_path, [1000])),
                                str(tmp_path / 'mixed'), executor=executor)
  assert rows[0]['error'].startswith('exit code 1: ailgin-train: ')
  assert '\x1b' not in rows[0]['error']
  assert 'batch_size 1000' in rows[0]['error'] and 'Traceback' not in rows[0]['error']
  # Where no node reads the driver's token in the sweep directory (another directory at its
  # path), the run fails with one line saying so, and the node is reported once.
  def blind(index):
    runner = executors.RayExecutor(index, num_cpus=2)
    runio.atomic_write(runner.check[0], 'a token of another sweep directory')
    return runner
  capsys.readouterr()
  rows = sweep_runner.run_sweep(sweeps.load(SMOKE), str(tmp_path / 'blind'), max_runs=2,
                                executor=blind)
  assert [r['status'] for r in rows] == ['failed'] * 2
  assert rows[0]['error'] == (f'no node of the Ray cluster that can take a run sees '
                              f'{tmp_path / "blind"} (the sweep directory and launch files must '
                              'be at the same paths on every node)')
  assert capsys.readouterr().err.count('does not see') == 1


def _log_steps(rundir, steps, total=200000):
  os.makedirs(rundir, exist_ok=True)
  with open(os.path.join(rundir, 'config.gin'), 'w') as f:
    f.write(f'num_env_steps = {total}\nRunConfig.num_env_steps = %num_env_steps\n')
  logs = metrics.MetricsWriter(rundir)
  for step in steps:
    logs.write('train', {'step': step, 'episode_return': 1.0})


def test_progress_line():
  rows = [{'status': 'done'}, {'status': 'running'}, {'status': 'failed'}, {'status': 'pending'}]
  assert monitor.progress_line(rows, 2, 2, 3600.0) == (
      '[sweep] done: 1, failed: 1, pending: 1, running: 1 | 2.0 runs/h | ~60 min left')
  assert monitor.progress_line(rows, 0, 4, 10.0).endswith('0.0 runs/h | time left unknown yet')


def test_driver_progress_counts_the_env_steps_of_started_runs(tmp_path):
  """A run resumed at 50k of 200k counts from there: 50k more env steps are a quarter run."""
  workdir = str(tmp_path)
  ids = ['a', 'b', 'c', 'd']
  progress = monitor.DriverProgress(workdir, ids)
  rows = lambda *statuses: [{'run_id': i, 'status': s} for i, s in zip(ids, statuses)]
  _log_steps(os.path.join(workdir, 'runs', 'a'), [50000])  # Resumed from its checkpoint.
  assert progress.done_and_left(rows('running', 'pending', 'pending', 'done')) == (0.0, 2.75)
  _log_steps(os.path.join(workdir, 'runs', 'a'), [100000])
  assert progress.done_and_left(rows('running', 'pending', 'pending', 'done')) == (0.25, 2.5)
  assert progress.line(rows('running', 'pending', 'pending', 'done'), 900.0).endswith(
      '| 1.0 runs/h | ~150 min left')
  _log_steps(os.path.join(workdir, 'runs', 'a'), [200000])
  progress.finished.append('a')
  _log_steps(os.path.join(workdir, 'runs', 'b'), [20000])  # First seen at 20k: counts from there.
  assert progress.done_and_left(rows('done', 'running', 'pending', 'done')) == (0.75, 1.9)
  _log_steps(os.path.join(workdir, 'runs', 'b'), [70000])
  assert progress.done_and_left(rows('done', 'running', 'pending', 'done')) == (1.0, 1.65)


def test_runs_claim_cores_of_their_own(tmp_path, monkeypatch):
  monkeypatch.setattr(processes, 'CORE_LOCK_DIR', str(tmp_path / 'cores'))
  allowed = sorted(os.sched_getaffinity(0))
  first, locks_a = processes.claim_cores(1)
  if len(allowed) > 1:
    second, locks_b = processes.claim_cores(1)
    assert second != first  # Two runs at once never share a core.
    for f in locks_b:
      f.close()
  for f in locks_a:
    f.close()
  again, locks = processes.claim_cores(len(allowed))  # Released cores can be claimed again.
  assert again == allowed
  for f in locks:
    f.close()
  with pytest.raises(RuntimeError, match='cores_per_run'):
    processes.claim_cores(len(allowed) + 1)


def test_a_pinned_run_sees_only_its_cores():
  core = sorted(os.sched_getaffinity(0))[-1]
  env, python = processes.pinned([core])
  out = subprocess.run(
      python + ['-c', 'import os; print(sorted(os.sched_getaffinity(0)), '
                'os.environ["OMP_NUM_THREADS"])'],
      env={**os.environ, **env}, capture_output=True, text=True, check=True)
  assert out.stdout.split() == [f'[{core}]', '1']


def _queued(capsys):
  """The run ids of the commands a dry run printed, in order."""
  return [line.split('--workdir=')[1].split()[0].rsplit('/', 1)[1]
          for line in capsys.readouterr().out.splitlines()]


def test_started_runs_go_first_then_every_configuration_s_first_seed(tmp_path, capsys):
  """A sweep stopped early has seed 0 of every cell, and half-done runs resume before new ones."""
  sweep = sweeps.load(SMOKE)
  sweep = dataclasses.replace(sweep, num_configs=2, seeds=(0, 1))
  workdir = str(tmp_path)
  started = sweep_runner.run_id(1, 'quickstart', 1)
  os.makedirs(os.path.join(workdir, 'runs', started))
  open(os.path.join(workdir, 'runs', started, checkpoints.CHECKPOINT), 'w').close()
  sweep_runner.print_commands(sweep, workdir)
  order = _queued(capsys)
  assert order == [started, sweep_runner.run_id(0, 'quickstart', 0),
                   sweep_runner.run_id(1, 'quickstart', 0), sweep_runner.run_id(0, 'quickstart', 1)]


class _Refuser:
  """An executor that records the index as it finds it and runs nothing (each run fails)."""
  seen = None

  def __init__(self, index):
    _Refuser.seen = {r['run_id']: r['status'] for r in index.rows()}

  def submit(self, rid, args, log_path):
    del rid, args, log_path
    future = concurrent.futures.Future()
    future.set_exception(RuntimeError('not run'))
    return future

  def shutdown(self):
    pass


def test_one_driver_per_sweep_directory_and_a_dead_driver_s_runs_are_pending_again(tmp_path):
  sweep = sweeps.load(SMOKE)
  workdir = str(tmp_path)
  sweep_runner.record(sweep, workdir)
  stale = sweep_runner.run_id(1, 'quickstart', 0)
  store.Index(workdir).set(stale, status='running')  # As a killed driver leaves it.
  status = subprocess.run([sys.executable, '-m', 'ailgin.commands.sweep', f'--workdir={workdir}',
                           '--status'], cwd=config.REPO_ROOT, capture_output=True, text=True,
                          check=True).stdout
  assert status.splitlines() == [
      'pending: 2, queued: 1',  # Marked running in the index, no attempt in its log.txt.
      f'queued {stale}: not started on any node yet',
      "no driver is running: the runs marked running were interrupted; the sweep's command "
      'resumes them']
  lock = store.claim_driver(workdir)  # A live driver: a second one is refused.
  assert store.driver_running(workdir)
  with pytest.raises(RuntimeError, match=rf'driven by another ailgin-sweep \(pid {os.getpid()}\)'):
    sweep_runner.run_sweep(sweep, workdir, executor=_Refuser)
  lock.close()
  assert not store.driver_running(workdir)
  rows = sweep_runner.run_sweep(sweep, workdir, executor=_Refuser)
  assert _Refuser.seen[stale] == 'pending'  # Queued again, not counted as running.
  assert [r['status'] for r in rows] == ['failed'] * 3
  assert not store.driver_running(workdir)  # The driver let go of the directory.


def test_status_tells_how_far_each_running_run_got_and_why_each_failed_run_failed(tmp_path):
  sweep = sweeps.load(SMOKE)
  workdir = str(tmp_path)
  sweep_runner.record(sweep, workdir)
  running, failed, _ = [sweep_runner.run_id(k, 'quickstart', 0) for k in range(3)]
  index = store.Index(workdir)
  index.set(running, status='running')
  index.set(failed, status='failed', error='exit code 1: ailgin-train: loss is not finite')
  index.commit()
  rundir = os.path.join(workdir, 'runs', running)
  _log_steps(rundir, (1000, 2000, 3000))
  with open(os.path.join(rundir, 'log.txt'), 'w') as f:
    f.write(f'{processes.ATTEMPT} host h (pid 1) at 2026-12-18 10:00:00\n')
  metrics.MetricsWriter(rundir).write('eval', {'step': 2000, 'eval_index': 0, 'return': 250.4,
                                             'normalized_return': 0.123})
  with open(os.path.join(rundir, 'train.jsonl'), 'a') as f:
    f.write('{"step": 4000, "episode_ret')  # The run is writing its next row.
  assert monitor.run_lines(workdir, index.rows()) == [
      f'running {running}: 3,000 of 200,000 env steps; evaluation 1 at 2,000: 0.12 normalized',
      f'failed {failed}: exit code 1: ailgin-train: loss is not finite']


def test_a_run_whose_result_is_in_its_directory_is_done(tmp_path, capsys):
  """Finished runs copied into a new sweep directory (their result.json) are not run again; their
  results are exported."""
  sweep = sweeps.load(SMOKE)
  workdir = str(tmp_path)
  copied = sweep_runner.run_id(1, 'quickstart', 0)
  os.makedirs(os.path.join(workdir, 'runs', copied))
  result = {'seed': 0, 'evals': [1.0, 2.0], 'normalized_evals': [0.1, 0.2],
            'train_episode_lengths': [5.0, 6.0], 'eval_steps': [300, 600],
            'normalized_avg': 0.15, 'normalized_final': 0.2}
  with open(os.path.join(workdir, 'runs', copied, 'result.json'), 'w') as f:
    json.dump(result, f)
  sweep_runner.print_commands(sweep, workdir)
  queued = _queued(capsys)
  assert queued == [sweep_runner.run_id(k, 'quickstart', 0) for k in (0, 2)]
  rows = sweep_runner.record(sweep, workdir).rows()  # As the sweep's command records it.
  assert {r['run_id']: r['status'] for r in rows}[copied] == 'done'
  exports.export(rows, str(tmp_path / 'results.csv'))
  table = {r['run_id']: r for r in csv.DictReader(open(tmp_path / 'results.csv'))}
  assert table[copied]['norm_eval_1'] == '0.2' and table[copied]['status'] == 'done'


def test_a_portable_copy_of_a_sweep_goes_on_where_it_stopped(tmp_path, capsys):
  """ailgin-sweep --portable_copy: finished runs without checkpoints, started ones left out (they
  start again, to end as uninterrupted runs); the copy queues only the runs that are not
  finished."""
  sweep = sweeps.load(SMOKE)
  workdir, copy = str(tmp_path / 'sweep'), str(tmp_path / 'copy')
  sweep_runner.run_sweep(sweep, workdir, max_runs=1)
  done, started = (sweep_runner.run_id(k, 'quickstart', 0) for k in (0, 1))
  shutil.copytree(os.path.join(workdir, 'runs', done), os.path.join(workdir, 'runs', started),
                  ignore=shutil.ignore_patterns('result.json'))  # As if stopped at its end.
  assert exports.portable_copy(workdir, copy) == (1, 1)
  assert not os.path.exists(os.path.join(copy, 'runs', done, checkpoints.CHECKPOINT))
  assert os.path.exists(os.path.join(copy, 'runs', done, 'result.json'))
  assert not os.path.exists(os.path.join(copy, 'runs', started))
  command = lambda flag: subprocess.run(  # Before the sweep's command indexed the copy.
      [sys.executable, '-m', 'ailgin.commands.sweep', f'--workdir={copy}', flag],
      cwd=config.REPO_ROOT, capture_output=True, text=True)
  note = (f'1 finished runs in {copy}/runs are not recorded in its index (a portable copy has '
          "none): the sweep's command with this --workdir records them")
  status = command('--status')
  assert status.returncode == 0 and status.stdout.splitlines() == ['no runs', note]
  exported = command(f'--export={tmp_path / "results.csv"}')
  assert exported.returncode != 0 and f'not exported: {note}' in exported.stderr
  assert not os.path.exists(tmp_path / 'results.csv')
  assert not os.path.exists(os.path.join(copy, store.INDEX))  # Read, not written.
  rows = sweep_runner.record(sweep, copy).rows()
  assert monitor.unrecorded_finished(copy, rows) == []
  sweep_runner.print_commands(sweep, copy)
  queued = _queued(capsys)
  assert queued == [started, sweep_runner.run_id(2, 'quickstart', 0)]
  assert {r['run_id']: r['status'] for r in rows}[done] == 'done'
  with pytest.raises(FileExistsError, match='not empty'):
    exports.portable_copy(workdir, copy)


def test_a_run_waiting_for_a_core_says_so_and_each_attempt_names_its_host(tmp_path):
  """The wait goes to the run's log, which --status reads: queued (no attempt yet), waiting
  (an attempt, no core yet) and running runs are told apart."""
  import socket  # pylint: disable=import-outside-toplevel
  lock_dir = tmp_path / 'locks'
  held = [processes.claim_cores(1, lock_dir=str(lock_dir))[1]
          for _ in os.sched_getaffinity(0)]  # Every core claimed.
  rundir = tmp_path / 'runs' / 'r'
  rundir.mkdir(parents=True)
  def run():  # A short command once a core is free: the help of ailgin-train.
    with contextlib.suppress(RuntimeError):
      processes.execute_run(['--helpshort'], str(rundir / 'log.txt'), 1,
                               env={'AILGIN_CORE_LOCK_DIR': str(lock_dir)})
  thread = threading.Thread(target=run)
  thread.start()
  rows = [{'run_id': 'r', 'status': 'running'}]
  for _ in range(100):
    if 'waiting' in monitor.run_lines(str(tmp_path), rows)[0]:
      break
    time.sleep(0.1)
  line = monitor.run_lines(str(tmp_path), rows)[0]
  assert line.startswith(f'waiting r: host {socket.gethostname()} (pid {os.getpid()}) at ')
  assert 'waiting for 1 free core(s)' in line
  assert monitor.summary(rows, str(tmp_path)) == 'waiting for a core: 1'
  assert monitor.summary(rows) == 'running: 1'  # The index's own statuses.
  for files in held:
    files[0].close()
  thread.join(60)
  log = (rundir / 'log.txt').read_text()
  assert log.count(processes.ATTEMPT) == 1 and '[ailgin-sweep] pinned to cores' in log


def test_runs_start_with_the_drivers_environment_and_a_gpu_share(monkeypatch):
  monkeypatch.setenv('AILGIN_SCORES', '/s/scores.json')
  monkeypatch.setenv('XLA_FLAGS', '--xla_x')
  monkeypatch.setenv('UNRELATED', '1')
  env = processes.run_environment()
  assert env['AILGIN_SCORES'] == '/s/scores.json' and env['XLA_FLAGS'] == '--xla_x'
  assert env['AILGIN_CORE_LOCK_DIR'] == processes.CORE_LOCK_DIR and 'UNRELATED' not in env
  assert 'XLA_PYTHON_CLIENT_PREALLOCATE' not in env
  quarter = processes.run_environment(0.25)
  assert quarter['XLA_PYTHON_CLIENT_PREALLOCATE'] == 'false'
  assert quarter['XLA_PYTHON_CLIENT_MEM_FRACTION'] == '0.237'
  assert 'XLA_PYTHON_CLIENT_MEM_FRACTION' not in processes.run_environment(1)


def test_an_attempt_whose_node_died_is_recorded_lost_and_the_retry_with_its_outcome(tmp_path):
  rundir = tmp_path / 'runs' / 'r'
  rundir.mkdir(parents=True)
  (rundir / 'log.txt').write_text(
      f'{processes.ATTEMPT} host old (pid 1) at 2020-01-01 00:00:00\n'  # An earlier driver's.
      f'{processes.ENDED} at 2020-01-01 00:10:00: exit code 1\n'
      f'{processes.ATTEMPT} host a (pid 7) at 2030-01-01 10:00:00\nailgin-train output\n'
      f'{processes.ATTEMPT} host b (pid 9) at 2030-01-01 10:05:00\n'
      f'{processes.ENDED} at 2030-01-01 10:30:00: exit code 0\n')
  index = store.Index(str(tmp_path))
  since = time.mktime(time.strptime('2029-12-31', '%Y-%m-%d'))
  index.add_attempts('r', str(rundir), since, 'done')
  rows = index.attempt_rows()
  assert [(a['host'], a['pid'], a['outcome']) for a in rows] == [('a', 7, 'lost'), ('b', 9, 'done')]
  assert rows[0]['ended'] is None and rows[1]['ended'] - rows[1]['started'] == 25 * 60
  assert monitor.attempt_lines(str(tmp_path)) == [
      'r: attempt on host a (pid 7) at 2030-01-01 10:00:00 lost (its worker or node died), retried']


def _ray_cli(*args):
  return [sys.executable, '-c',
          'import sys; from ray.scripts.scripts import main; sys.exit(main())', *args]


def _can_unshare_mounts():
  return shutil.which('unshare') is not None and subprocess.run(
      ['unshare', '-m', 'true'], capture_output=True, check=False).returncode == 0


def _evals(workdir):
  runs = os.path.join(workdir, 'runs')
  return {rid: [{k: v for k, v in row.items() if k != 'time'}
                for row in metrics.MetricsWriter(os.path.join(runs, rid)).read('eval')]
          for rid in sorted(os.listdir(runs))}


@pytest.mark.skipif(not _can_unshare_mounts(), reason='needs mount namespaces (unshare -m)')
def test_a_ray_cluster_loses_a_node_mid_run_and_skips_one_that_cannot_see_the_sweep(tmp_path):
  """A real three-node cluster on this machine: one node (its own mount namespace, the test's
  directory hidden under a tmpfs) cannot see the sweep, one is killed mid-run. Started from
  another directory with a relative --workdir, every run ends done once, evaluations identical
  to the local backend's; the blind node is reported once, the lost attempt recorded."""
  pytest.importorskip('ray')
  from ray import cluster_utils  # pylint: disable=import-outside-toplevel
  shared = tmp_path / 'shared'
  shared.mkdir()
  (shared / 'often.gin').write_text('RunConfig.checkpoint_interval = 100\n')
  sweep_file = shared / 'sweep.toml'
  sweep_file.write_text(open(SMOKE).read().replace('[bindings]', 'gin_files = ["often.gin"]\n'
                                                   '[bindings]'))
  local = str(tmp_path / 'local')
  sweep_runner.run_sweep(sweeps.load(str(sweep_file)), local, workers=2)

  cluster = cluster_utils.Cluster(initialize_head=True, head_node_args={'num_cpus': 0})
  blind = None
  try:
    good = [cluster.add_node(num_cpus=1) for _ in range(2)]
    blind = subprocess.Popen(
        ['unshare', '-m', 'sh', '-c', f'mount -t tmpfs tmpfs {tmp_path} && exec "$@"', 'sh',
         *_ray_cli('start', f'--address={cluster.address}', '--num-cpus=1', '--block')],
        start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    cluster.wait_for_nodes()
    elsewhere = tmp_path / 'elsewhere'
    elsewhere.mkdir()
    driver = subprocess.Popen(
        [sys.executable, '-m', 'ailgin.commands.sweep', f'--sweep={sweep_file}',
         '--workdir=rel/sweep', '--backend=ray', f'--ray_address={cluster.address}'],
        cwd=elsewhere, stderr=subprocess.PIPE, text=True)
    workdir = elsewhere / 'rel' / 'sweep'
    victim, deadline = None, time.time() + 300
    while victim is None and time.time() < deadline:  # A run past its first checkpoint.
      for rundir in (workdir / 'runs').glob('*'):
        lines = [a for a in processes.attempts(str(rundir)) if a[3] is None]
        if lines and (rundir / 'checkpoint.npz').exists():
          node = lines[-1][0].split('/')[1]
          victim = next(n for n in good if n.node_id.startswith(node))
      time.sleep(0.2)
    assert victim is not None, 'no run reached a checkpoint'
    cluster.remove_node(victim, allow_graceful=False)
    _, err = driver.communicate(timeout=600)
    assert driver.returncode == 0, err
  finally:
    if blind is not None:
      os.killpg(blind.pid, signal.SIGKILL)
    cluster.shutdown()
  rows = store.read_index(str(workdir))
  assert [r['status'] for r in rows] == ['done'] * 3
  assert _done_lines(str(workdir)) == _done_lines(local)
  assert _evals(str(workdir)) == _evals(local)
  blind_lines = [line for line in err.splitlines() if 'does not see' in line]
  assert len(blind_lines) == 1 and str(tmp_path) in blind_lines[0], err
  attempts = store.Index(str(workdir), read_only=True).attempt_rows()
  assert sorted(a['outcome'] for a in attempts) == ['done'] * 3 + ['lost']
  assert {a['host'].split('/')[1] for a in attempts} <= {n.node_id[:8] for n in good}


def _fake_sweep(path):
  """A sweep directory by hand: a finished run (result, logs, TensorBoard events, checkpoint)
  and a started one (a checkpoint only)."""
  done = path / 'runs' / 'c000000-quickstart-s0'
  (done / 'tb').mkdir(parents=True)
  for name, text in (('result.json', '{"avg": 1.0}'), ('train.jsonl', '{"step": 1}\n'),
                     ('config.gin', "task = 'x'\n"), (checkpoints.CHECKPOINT, 'arrays'),
                     ('tb/events.out', 'events')):
    (done / name).write_text(text)
  started = path / 'runs' / 'c000001-quickstart-s0'
  started.mkdir()
  (started / checkpoints.CHECKPOINT).write_text('arrays')
  return done


def test_a_portable_copy_archive_is_the_same_bytes_and_unpacks_to_the_finished_runs(tmp_path):
  """--portable_copy=X.tar.gz: the finished runs without checkpoints or TensorBoard events, the
  same bytes when written again; --unpack gives back exactly those files in a new directory."""
  done = _fake_sweep(tmp_path / 'sweep')
  first, again = str(tmp_path / 'a.tar.gz'), str(tmp_path / 'b.tar.gz')
  assert exports.portable_copy(str(tmp_path / 'sweep'), first) == (1, 1)
  os.utime(done / 'train.jsonl', (1, 1))  # Times and owners do not reach the archive.
  exports.portable_copy(str(tmp_path / 'sweep'), again)
  assert open(first, 'rb').read() == open(again, 'rb').read()
  with pytest.raises(FileExistsError, match='new file'):
    exports.portable_copy(str(tmp_path / 'sweep'), first)
  out = subprocess.run([sys.executable, '-m', 'ailgin.commands.sweep',
                        f'--workdir={tmp_path / "copy"}', f'--unpack={first}'],
                       cwd=config.REPO_ROOT, capture_output=True, text=True)
  assert out.returncode == 0 and ': 1 runs from ' in out.stdout, out.stderr
  unpacked = sorted(str(p.relative_to(tmp_path / 'copy')) for p in (tmp_path / 'copy').rglob('*'))
  assert unpacked == ['runs', 'runs/c000000-quickstart-s0',
                      'runs/c000000-quickstart-s0/config.gin',
                      'runs/c000000-quickstart-s0/result.json',
                      'runs/c000000-quickstart-s0/train.jsonl']
  assert (tmp_path / 'copy' / 'runs' / 'c000000-quickstart-s0' / 'result.json').read_text() == \
      '{"avg": 1.0}'


def test_a_sweep_kept_in_parts_adds_only_its_new_runs_and_unpacks_whole(tmp_path):
  """--since_copies: the next part holds only the finished runs the earlier parts lack; --unpack
  takes the parts together and refuses two parts holding one run, before a file is written."""
  sweep = tmp_path / 'sweep'
  _fake_sweep(sweep)
  first, second = str(tmp_path / 'a.tar.gz'), str(tmp_path / 'b.tar.gz')
  exports.portable_copy(str(sweep), first)
  (sweep / 'runs' / 'c000001-quickstart-s0' / 'result.json').write_text('{"avg": 0.5}')
  command = [sys.executable, '-m', 'ailgin.commands.sweep']
  out = subprocess.run(command + [f'--workdir={sweep}', f'--portable_copy={second}',
                                  f'--since_copies={first}'],
                       cwd=config.REPO_ROOT, capture_output=True, text=True)
  assert out.returncode == 0 and f'finished runs not in {first} 1;' in out.stdout, out.stderr
  assert exports.archived_runs([second]) == {'c000001-quickstart-s0'}
  assert exports.archived_runs([first]) == {'c000000-quickstart-s0'}
  out = subprocess.run(command + [f'--workdir={tmp_path / "copy"}', f'--unpack={first},{second}'],
                       cwd=config.REPO_ROOT, capture_output=True, text=True)
  assert out.returncode == 0 and ': 2 runs from ' in out.stdout, out.stderr
  assert (tmp_path / 'copy' / 'runs' / 'c000001-quickstart-s0' / 'result.json').read_text() == \
      '{"avg": 0.5}'
  out = subprocess.run(command + [f'--workdir={tmp_path / "twice"}', f'--unpack={first},{first}'],
                       cwd=config.REPO_ROOT, capture_output=True, text=True)
  assert out.returncode != 0 and 'Traceback' not in out.stderr
  assert out.stderr.strip().splitlines()[-1] == (
      f'ailgin-sweep: {first} and {first} both hold run c000000-quickstart-s0: the parts of a '
      'portable copy hold different runs.')
  assert not (tmp_path / 'twice').exists() or not any((tmp_path / 'twice').iterdir())
  out = subprocess.run(command + [f'--workdir={sweep}', f'--since_copies={first}'],
                       cwd=config.REPO_ROOT, capture_output=True, text=True)
  assert out.returncode != 0 and '--since_copies goes with --portable_copy' in out.stderr


@pytest.mark.parametrize('member', ['link', 'outside', 'not_runs'])
def test_an_archive_with_anything_but_run_files_is_refused_before_a_file_is_written(tmp_path,
                                                                                     member):
  import tarfile  # pylint: disable=import-outside-toplevel
  path = tmp_path / 'bad.tar.gz'
  with tarfile.open(path, 'w:gz') as tar:
    ok = tarfile.TarInfo('runs/c000000-quickstart-s0/result.json')
    ok.size = 2
    tar.addfile(ok, io.BytesIO(b'{}'))
    bad = tarfile.TarInfo({'link': 'runs/x/link', 'outside': 'runs/../../evil',
                           'not_runs': 'setup.py'}[member])
    if member == 'link':
      bad.type, bad.linkname = tarfile.SYMTYPE, '/etc/passwd'
    else:
      bad.size = 1
    tar.addfile(bad, io.BytesIO(b'x'))
  out = subprocess.run([sys.executable, '-m', 'ailgin.commands.sweep',
                        f'--workdir={tmp_path / "copy"}', f'--unpack={path}'],
                       cwd=config.REPO_ROOT, capture_output=True, text=True)
  assert out.returncode != 0 and 'Traceback' not in out.stderr
  assert 'is not a run file of a portable copy' in out.stderr.strip().splitlines()[-1]
  assert not (tmp_path / 'copy').exists() or not any((tmp_path / 'copy').iterdir())
