#!/usr/bin/env bash
# Write requirements.txt: the exact versions of every dependency of the package with its
# test and bench extras, for Python 3.11, resolved from PyPI now. Commit the result with the
# figures it produced. Needs uv (pip install uv); pip-tools' pip-compile gives the same file.
set -euo pipefail
cd "$(dirname "$0")/.."
uv pip compile pyproject.toml --extra test --extra bench --python-version 3.11 \
  --no-emit-index-url --no-emit-find-links -o requirements.txt "$@"
