"""The repository passes its lint rules (ruff.toml: pycodestyle, pyflakes, import order, docstring
form, quotes, bugbear, comprehensions): ``ruff check`` over every tracked Python file."""
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _ruff() -> list[str]:
    exe = Path(sys.executable).with_name('ruff')
    if exe.exists():
        return [str(exe)]
    found = shutil.which('ruff')
    assert found, 'ruff is not installed: it is pinned in requirements.txt (make setup)'
    return [found]


def test_ruff_check_is_clean():
    res = subprocess.run(_ruff() + ['check', '--no-cache', '--output-format', 'concise', '.'],
                         cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout[-6000:] + res.stderr[-2000:]


def test_the_rules_are_the_repository_s():
    """Ruff reads the repository's ruff.toml (not a user's or a parent folder's config)."""
    res = subprocess.run(_ruff() + ['check', '--show-settings', 'test/test_lint.py'], cwd=ROOT,
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert str(ROOT / 'ruff.toml') in res.stdout, res.stdout[:500]
