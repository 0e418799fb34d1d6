"""The science and the machinery never import Qt (design rule; napari enforces the same)."""

import json
import subprocess
import sys

HEADLESS_PACKAGES = ["studio.core", "studio.engine", "studio.session", "studio.synth", "studio.rig",
                     "studio.calibration", "studio.cli", "studio.reconstruct"]
QT_MODULES = ("PySide6", "PyQt5", "PyQt6", "pyqtgraph", "pyvistaqt", "qtpy", "superqt")

PROBE = r"""
import importlib, json, pkgutil, sys
imported, missing = [], []
for name in %r:
    try:
        pkg = importlib.import_module(name)
    except ModuleNotFoundError as exc:
        if exc.name == name:  # the package does not exist yet (later issues add it)
            missing.append(name)
            continue
        raise
    imported.append(name)
    for info in pkgutil.walk_packages(getattr(pkg, "__path__", []), name + "."):
        importlib.import_module(info.name)
        imported.append(info.name)
qt = sorted({m.split(".")[0] for m in sys.modules} & set(%r))
print(json.dumps({"imported": imported, "missing": missing, "qt": qt}))
"""


def test_headless_packages_import_no_qt():
    out = subprocess.run([sys.executable, "-c", PROBE % (HEADLESS_PACKAGES, QT_MODULES)],
                         capture_output=True, text=True, check=True)
    report = json.loads(out.stdout.strip().splitlines()[-1])
    assert "studio.core" in report["imported"] and "studio.engine" in report["imported"]
    assert len(report["imported"]) > 5, report
    assert report["qt"] == [], f"Qt imported by headless packages: {report['qt']}"


def test_probe_detects_qt():
    """The probe itself must see a Qt import, or the test above would prove nothing."""
    out = subprocess.run([sys.executable, "-c", PROBE % (["studio.gui.bridge"], QT_MODULES)],
                         capture_output=True, text=True, check=True)
    assert "PySide6" in json.loads(out.stdout.strip().splitlines()[-1])["qt"]
