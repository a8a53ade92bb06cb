"""The files a contributor touches per extension point, as docs/architecture.md's "Extension
points" names them (tests/test_docs.py checks that each exists).

  python3 bench/extension_points.py

Prints one line per extension point: the count of files its "Files:" paragraph names, the
files, then the tests its "Test:" paragraph names.
"""
import os
import re
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PATH = re.compile(r'`([\w./-]+(?:/|\.py|\.gin|\.toml))(?:::\w+)?`')


def extension_points(text):
  """{title: (files, tests)} of the guide's "Extension points" section: the repository paths
  in backquotes of each entry's "Files:" and "Test:" paragraphs."""
  section = text.split('## Extension points', 1)[1].split('\n## ', 1)[0]
  out = {}
  for entry in section.split('\n### ')[1:]:
    title, body = entry.split('\n', 1)
    paragraphs = {p.split(':', 1)[0]: p for p in body.strip().split('\n\n')}
    named = lambda key: list(dict.fromkeys(PATH.findall(paragraphs.get(key, ''))))
    out[title.strip()] = (named('Files'), named('Test'))
  return out


def main():
  with open(os.path.join(ROOT, 'docs', 'architecture.md')) as f:
    points = extension_points(f.read())
  for title, (files, tests) in points.items():
    print(f'{title}: {len(files)} file{"" if len(files) == 1 else "s"} '
          f'({", ".join(files) or "none"}); '
          f'tests: {", ".join(tests)}')


if __name__ == '__main__':
  sys.exit(main())
