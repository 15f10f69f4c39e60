# Sourced by tools/demo, tools/test and the other tools: make sure the
# checkout's .venv exists and holds this checkout's package and extras.
# Created on first use, reused afterwards; reinstalled when pyproject.toml changes.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"
PY="${PYTHON:-python3}"
stamp="$VENV/.dbw-bridge-installed"
want="$(sha256sum "$ROOT/pyproject.toml" | cut -d' ' -f1)"
if [ ! -x "$VENV/bin/python" ]; then
    echo "tools: creating $VENV (first use)" >&2
    "$PY" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "dbw-bridge needs Python >= 3.11, found " + sys.version.split()[0])'
    "$PY" -m venv "$VENV"
fi
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
    echo "tools: installing dbw-bridge and its dev extras into $VENV" >&2
    "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check --upgrade pip >&2
    "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check -e "$ROOT[dev]" >&2
    echo "$want" > "$stamp"
fi
export PATH="$VENV/bin:$PATH"
