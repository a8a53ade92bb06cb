"""Every public function of ailgin is annotated: mypy (.ci/run) then checks its body."""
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
