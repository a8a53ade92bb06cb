"""Shape counts of a checkout: README lines, the arguments of the run builder
and the loops, batch lookups by string key, and the modules over 300 lines.

  python bench/code_shape.py [CHECKOUT]       # default: this one
"""
import ast
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BATCH_FIELDS = ('obs', 'action', 'next_obs', 'reward', 'terminal', 'mask', 'logp', 'advantage',
                'return', 'pre_tanh')


def arguments(root, path, cls, name):
  """The parameters of function ``name`` (a method of ``cls`` where given), self excluded."""
  for node in ast.walk(ast.parse(open(os.path.join(root, path)).read())):
    owner = node.body if isinstance(node, ast.ClassDef) and node.name == cls else None
    for f in owner or ([node] if cls is None else []):
      if isinstance(f, ast.FunctionDef) and f.name == name:
        args = f.args
        return len(args.args) + len(args.kwonlyargs) - (cls is not None)
  return None


def main(root):
  lookups, big = 0, []
  for directory, _, files in os.walk(os.path.join(root, 'ailgin')):
    for name in files:
      if name.endswith('.py'):
        path = os.path.join(directory, name)
        with open(path) as f:
          source = f.read()
        if source.count('\n') > 300:
          big.append(f'{os.path.relpath(path, root)} {source.count(chr(10))}')
        lookups += sum(isinstance(n, ast.Subscript) and isinstance(n.slice, ast.Constant)
                       and n.slice.value in BATCH_FIELDS for n in ast.walk(ast.parse(source)))
  with open(os.path.join(root, 'README.md')) as f:
    print('README lines:', f.read().count('\n'))
  print('Experiment.__init__ arguments:',
        arguments(root, 'ailgin/run/experiment.py', 'Experiment', '__init__'))
  print('offpolicy.train arguments:', arguments(root, 'ailgin/run/offpolicy.py', None, 'train'))
  print('onpolicy.train arguments:', arguments(root, 'ailgin/run/onpolicy.py', None, 'train'))
  print('batch lookups by string key:', lookups)
  print('modules over 300 lines:', ', '.join(sorted(big, key=lambda s: -int(s.split()[-1]))))


if __name__ == '__main__':
  main(sys.argv[1] if len(sys.argv) > 1 else ROOT)
