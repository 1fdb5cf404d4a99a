"""Campaign configuration: the schema, the validating loader, the JSON Schema and key reference."""

from benchfit.config.jsonschema import json_schema, markdown_reference
from benchfit.config.load import CampaignConfig, load_config
from benchfit.config.schema import SCHEMA_VERSION

__all__ = ["SCHEMA_VERSION", "CampaignConfig", "json_schema", "load_config", "markdown_reference"]
