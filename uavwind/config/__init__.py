"""Configuration: TOML files with ``extends``, the schema of every key, validation.

The only package that reads settings files.  ``load`` gives a validated ``Config``;
``schema()`` is the single description of every section and key (``CORE`` plus the tables
that the registered components declare).
"""

from uavwind.config.files import CONFIG_DIR, Overrides, parse_assignment, parse_assignments, section_origin
from uavwind.config.schema import AXES_PREFIX, CORE, HEADING_KEY, axis_values, key_spec, markdown_reference, schema
from uavwind.config.validation import Config, component_names, component_table, load, validate
from uavwind.errors import ConfigError

__all__ = ["AXES_PREFIX", "CONFIG_DIR", "CORE", "Config", "ConfigError", "HEADING_KEY", "axis_values", "component_names",
           "Overrides", "component_table", "key_spec", "load", "markdown_reference", "parse_assignment",
           "parse_assignments", "schema", "section_origin",
           "validate"]
