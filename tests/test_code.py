"""The shape of ailgin's code: every public function annotated (mypy, in .ci/run, then checks its
body), no function of more than 8 parameters or 60 lines, no module of more than 400 lines."""
import ast
import glob
import os

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def public_functions(tree):
  """(qualified name, node) of the module's and its classes' functions not named _x."""
  for node in tree.body:
    if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
      yield node.name, node
    elif isinstance(node, ast.ClassDef):
      for item in node.body:
        if isinstance(item, (ast.FunctionDef, ast.AsyncFunctionDef)):
          yield f'{node.name}.{item.name}', item


def unannotated(node):
  """What of a function's signature has no annotation: its parameters, then 'return'."""
  a = node.args
  params = a.posonlyargs + a.args + a.kwonlyargs + [p for p in (a.vararg, a.kwarg) if p]
  out = [p.arg for p in params if p.annotation is None and p.arg not in ('self', 'cls')]
  if node.returns is None and node.name != '__init__':
    out.append('return')
  return out


def test_every_public_function_is_annotated():
  bad = []
  for path in sorted(glob.glob(os.path.join(ROOT, 'ailgin', '**', '*.py'), recursive=True)):
    with open(path) as f:
      tree = ast.parse(f.read())
    for name, node in public_functions(tree):
      if not node.name.startswith('_') or node.name == '__init__':
        missing = unannotated(node)
        if missing:
          bad.append(f'{os.path.relpath(path, ROOT)}:{node.lineno} {name}: {", ".join(missing)}')
  assert not bad, '\n'.join(bad)


def test_the_check_finds_a_missing_annotation():
  tree = ast.parse('def f(a: int, b) -> int:\n  pass\nclass C:\n  def g(self, x: int):\n    pass\n'
                   '  def _h(self, y):\n    pass\n')
  found = {name: unannotated(node) for name, node in public_functions(tree)
           if not node.name.startswith('_')}
  assert found == {'f': ['b'], 'C.g': ['return']}


MAX_PARAMETERS, MAX_FUNCTION_LINES, MAX_MODULE_LINES = 8, 60, 400


def too_big(path, text):
  """What of the module ``text`` passes the limits: itself, then its functions."""
  out = []
  lines = len(text.splitlines())
  if lines > MAX_MODULE_LINES:
    out.append(f'{path}: {lines} lines')
  for node in ast.walk(ast.parse(text)):
    if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
      a = node.args
      params = [p.arg for p in a.posonlyargs + a.args + a.kwonlyargs + [a.vararg, a.kwarg] if p]
      params = [p for p in params if p not in ('self', 'cls')]
      length = node.end_lineno - node.lineno + 1
      if len(params) > MAX_PARAMETERS or length > MAX_FUNCTION_LINES:
        out.append(f'{path}:{node.lineno} {node.name}: {len(params)} parameters, {length} lines')
  return out


def test_no_function_or_module_is_too_big():
  bad = []
  for path in sorted(glob.glob(os.path.join(ROOT, 'ailgin', '**', '*.py'), recursive=True)):
    with open(path) as f:
      bad += too_big(os.path.relpath(path, ROOT), f.read())
  assert not bad, '\n'.join(bad)


def test_the_size_check_finds_a_long_function_and_many_parameters():
  many = 'def f(' + ', '.join(f'a{i}' for i in range(9)) + '):\n  pass\n'
  long = 'class C:\n  def g(self, x):\n' + '    x += 1\n' * 60
  assert [m.split(' ', 1)[1] for m in too_big('m.py', many + long)] == [
      'f: 9 parameters, 2 lines', 'g: 1 parameters, 61 lines']
  assert too_big('m.py', 'x = 1\n' * 401) == ['m.py: 401 lines']
