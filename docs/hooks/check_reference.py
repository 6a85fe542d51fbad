"""A build check (an mkdocs hook): every public function and class of the package has its
entry in the generated API reference, so a module the reference generator skipped, or a
renderer that drops members, fails the build instead of shipping a reference with holes."""

import ast
import re
import sys
from pathlib import Path

from mkdocs.exceptions import PluginError

sys.path.insert(0, str(Path(__file__).resolve().parent))
from package_sources import public_modules  # noqa: E402


def _public():
    """``module.name`` of every public top-level function and class, read from the sources."""
    for module, path in public_modules():
        for node in ast.parse(path.read_text()).body:
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) and not node.name.startswith("_"):
                yield f"{module}.{node.name}"


def on_post_build(config, **kwargs):
    ids = set()
    for page in Path(config["site_dir"], "reference", "api").rglob("*.html"):
        ids |= set(re.findall(r'id="(uavwind[\w.]*)"', page.read_text()))
    expected = list(_public())
    missing = [name for name in expected if name not in ids]
    if not expected or missing:
        raise PluginError(f"the API reference lacks {len(missing)} of {len(expected)} public functions and classes: "
                          + ", ".join(missing[:20]))
