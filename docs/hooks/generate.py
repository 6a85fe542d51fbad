"""Pages the docs build generates (mkdocs-gen-files): one source for each.

* ``configuration.md`` gets the table of every key from ``uavwind.config.schema`` (the
  schema is the only source; a key without a doc or an example fails the build);
* ``reference/api/``: one page per module of the package, rendered from its docstrings by
  mkdocstrings, and its navigation;
* ``report.md`` and ``figures/``: ``experiments/REPORT.md`` and its figures;
* ``performance.md``: ``benchmarks/README.md``.
"""

import tomllib
import sys
from pathlib import Path

import mkdocs_gen_files
from mkdocs.exceptions import PluginError

from uavwind.config import CONFIG_DIR, markdown_reference, schema

sys.path.insert(0, str(Path(__file__).resolve().parent))
from package_sources import ROOT, public_modules  # noqa: E402


def _configuration() -> None:
    undocumented = [f"{section}.{key}" for section, keys in schema().items() for key, spec in keys.items()
                    if not spec.doc.strip() or not str(spec.example).strip()]
    if undocumented:
        raise PluginError(f"config keys without a doc or an example: {', '.join(undocumented)}")
    count = sum(len(keys) for keys in schema().values())
    with mkdocs_gen_files.open("configuration.md", "a") as page:
        page.write(f"\n## Every key\n\nGenerated from the schema ({count} keys in {len(schema())} sections; "
                   "a component's keys are its own table).  *allowed* is what validation accepts, in its own "
                   "words; a *required* key has no default of its own and is shown with its value in "
                   "`configs/scaneagle.toml`, the defaults of NOTES section 2, which the other configs extend.\n\n")
        page.write(markdown_reference(tomllib.loads((CONFIG_DIR / "scaneagle.toml").read_text())) + "\n")


def _api() -> None:
    nav = mkdocs_gen_files.Nav()
    for name, path in public_modules():
        parts = tuple(name.split("."))
        if path.name == "__init__.py":
            doc = Path(*parts[1:], "index.md")
        else:
            doc = Path(*parts[1:]).with_suffix(".md")
        nav[parts] = doc.as_posix()
        with mkdocs_gen_files.open(Path("reference/api", doc), "w") as page:
            page.write(f"# `{name}`\n\n::: {name}\n")
        mkdocs_gen_files.set_edit_path(Path("reference/api", doc), path.relative_to(ROOT))
    with mkdocs_gen_files.open("reference/api/SUMMARY.md", "w") as summary:
        summary.writelines(nav.build_literate_nav())


def _copies() -> None:
    with mkdocs_gen_files.open("report.md", "w") as page:
        page.write((ROOT / "experiments/REPORT.md").read_text())
    for figure in sorted((ROOT / "experiments/figures").glob("*.png")):
        with mkdocs_gen_files.open(f"figures/{figure.name}", "wb") as out:
            out.write(figure.read_bytes())
    with mkdocs_gen_files.open("performance.md", "w") as page:
        page.write((ROOT / "benchmarks/README.md").read_text())


_configuration()
_api()
_copies()
