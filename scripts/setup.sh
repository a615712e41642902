#!/usr/bin/env bash
# Create .venv and install the project with its test dependencies (again only when
# pyproject.toml changed). Prints one progress line per stage on stderr, pip's full log
# (.venv/pip.log) only when a stage fails, and the venv's python on stdout's last line.
set -euo pipefail
cd "$(dirname "$0")/.."
venv=.venv
stamp=$venv/.installed-$(sha256sum pyproject.toml | cut -c1-16)
log=$venv/pip.log

quietly() {  # quietly "what is done" command...: its output into the log; on failure the log's tail and path
  if ! "${@:2}" >>"$log" 2>&1; then
    echo "failed: $1; the last lines of $PWD/$log:" >&2
    tail -n 30 "$log" >&2
    echo "(the whole log: $PWD/$log)" >&2
    exit 1
  fi
}

stage() {  # stage "what is done" command...: a progress line, then the command quietly
  echo "$1" >&2
  quietly "$@"
}

if [ ! -f "$stamp" ]; then
  mkdir -p "$venv"
  : >"$log"
  if [ ! -x "$venv/bin/python" ]; then
    stage "setting up $venv (first time, a few minutes)" python3 -m venv "$venv"
    quietly "updating pip in $venv" "$venv/bin/python" -m pip install --disable-pip-version-check --upgrade pip
  fi
  stage "installing the project and its test dependencies" \
    "$venv/bin/python" -m pip install --disable-pip-version-check -e ".[test,interop,sweep,mutation,tune,docs]"
  rm -f "$venv"/.installed-*
  touch "$stamp"
fi
echo "$PWD/$venv/bin/python"
