"""The architecture, enforced: import contracts (layers and forbidden imports) and no Qt at run time.

The contracts live in ``pyproject.toml`` (``[tool.importlinter]``, as napari keeps its own) and are
checked here with import-linter, which counts imports inside functions too. A second check imports
every module outside ``studio.gui`` in a fresh interpreter and fails if a Qt binding got loaded
(it catches what a static graph cannot: ``importlib`` calls, plugins).
"""

import json
import pkgutil
import subprocess
import sys
from pathlib import Path

import studio

ROOT = Path(__file__).resolve().parents[1]
QT_MODULES = ("PySide6", "PyQt5", "PyQt6", "pyqtgraph", "pyvistaqt", "qtpy", "superqt")
#: every package of the studio but the GUI: core, session, rig, engine, synth, calibration, app,
#: cli, and those added later (sync, reconstruct, ...) without editing this test
HEADLESS_PACKAGES = sorted(f"studio.{m.name}" for m in pkgutil.iter_modules(studio.__path__)
                           if m.ispkg and m.name != "gui")

PROBE = r"""
import importlib, json, pkgutil, sys
imported = []
for name in %r:
    pkg = importlib.import_module(name)
    imported.append(name)
    for info in pkgutil.walk_packages(getattr(pkg, "__path__", []), name + "."):
        importlib.import_module(info.name)
        imported.append(info.name)
qt = sorted({m.split(".")[0] for m in sys.modules} & set(%r))
print(json.dumps({"imported": imported, "qt": qt}))
"""


def _lint(config: Path) -> tuple[int, str]:
    out = subprocess.run([sys.executable, "-c", "import sys; from importlinter.cli import lint_imports_command; "
                          "sys.argv = ['lint-imports', '--config', sys.argv[1], '--no-cache']; lint_imports_command()",
                          str(config)], capture_output=True, text=True, cwd=ROOT)
    return out.returncode, out.stdout + out.stderr


def test_import_contracts_are_kept():
    code, report = _lint(ROOT / "pyproject.toml")
    assert "Contracts:" in report and " 0 broken" in report, report
    assert code == 0, report


def test_a_broken_contract_is_reported(tmp_path):
    """The checker must see a violation, or the test above would prove nothing: the session reads
    tone curves from the core, so "session never imports core" must break."""
    cfg = tmp_path / "contracts.toml"
    cfg.write_text('[tool.importlinter]\nroot_packages = ["studio"]\n\n[[tool.importlinter.contracts]]\n'
                   'name = "deliberately wrong"\ntype = "forbidden"\nsource_modules = ["studio.session"]\n'
                   'forbidden_modules = ["studio.core"]\n')
    code, report = _lint(cfg)
    assert code != 0 and "BROKEN" in report and "studio.session" in report, report


def test_headless_packages_import_no_qt():
    assert {"studio.core", "studio.engine", "studio.app", "studio.cli"} <= set(HEADLESS_PACKAGES)
    out = subprocess.run([sys.executable, "-c", PROBE % (HEADLESS_PACKAGES, QT_MODULES)],
                         capture_output=True, text=True, check=True)
    report = json.loads(out.stdout.strip().splitlines()[-1])
    assert len(report["imported"]) > 20, report
    assert report["qt"] == [], f"Qt imported by headless packages: {report['qt']}"


def test_probe_detects_qt():
    """The probe itself must see a Qt import, or the test above would prove nothing."""
    out = subprocess.run([sys.executable, "-c", PROBE % (["studio.gui.bridge"], QT_MODULES)],
                         capture_output=True, text=True, check=True)
    assert "PySide6" in json.loads(out.stdout.strip().splitlines()[-1])["qt"]
