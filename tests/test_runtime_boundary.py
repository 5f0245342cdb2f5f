"""The runtime knows no domain: nothing under services/ imports the simulator, the controller, teleop,
locomotion, the policies, the episodes or the CLI that composes them; the ``chorus`` command lives above
all of them in cli/."""

import ast
import json
import subprocess
import sys

from tests.conftest import ROOT

# What the runtime may stand on: itself, messages and topics, robot descriptions, deployment manifests.
RUNTIME_MAY_IMPORT = {"services", "schemas", "robots", "deploy"}
FIRST_PARTY = {path.parent.name for path in ROOT.glob("*/*.py")}  # services/ is a namespace package
RUNTIME_MODULES = sorted(".".join(path.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
                         for path in (ROOT / "services").rglob("*.py"))


def imported_packages(path) -> set[str]:
    """The top-level packages a module imports, anywhere in it (a lazy import inside a function too)."""
    packages = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            packages.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            packages.add(node.module.split(".")[0])
    return packages


def test_no_runtime_module_imports_a_domain():
    assert {"sim_service", "wbc_service", "policy_service", "episodes", "cli"} <= FIRST_PARTY
    offenders = {}
    for path in sorted((ROOT / "services").rglob("*.py")):
        domains = (imported_packages(path) & FIRST_PARTY) - RUNTIME_MAY_IMPORT
        if domains:
            offenders[str(path.relative_to(ROOT))] = sorted(domains)
    assert not offenders, f"the runtime imports domains: {offenders}"


def test_importing_every_runtime_module_loads_no_domain():
    """What the modules pull in through schemas, robots and deploy counts too: a fresh interpreter
    imports each runtime module and lists the first-party packages it then holds."""
    probe = ("import importlib, json, sys\n"
             f"for name in {RUNTIME_MODULES!r}:\n"
             "    importlib.import_module(name)\n"
             "print(json.dumps(sorted({m.split('.')[0] for m in sys.modules})))")
    result = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    loaded = set(json.loads(result.stdout.splitlines()[-1])) & FIRST_PARTY
    assert "services" in loaded and not loaded - RUNTIME_MAY_IMPORT, sorted(loaded - RUNTIME_MAY_IMPORT)


def test_the_chorus_command_is_composed_above_the_runtime():
    import tomllib

    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    assert scripts["chorus"] == "cli.app:app"
    assert {"services", "episodes", "policy_service", "sim_service"} <= imported_packages(ROOT / "cli" / "app.py")
