"""The manifest's JSON Schema and its reference page, both from the pydantic models the loader
validates with (manifest_schema.py), so the schema an editor checks, the page a user reads and
the loader never disagree. `hsi-render schema` prints the first; the docs build the second."""
import json

from scenes.sequence.manifest_schema import SequenceManifest

SCHEMA_ID = "https://hsi-render.org/schema/sequence-1.json"  # names the schema; nothing fetches it
SCHEMA_FILE = "sequence.schema.json"  # committed beside the docs (docs/), checked current by a test


def json_schema() -> dict:
    """The sequence manifest's JSON Schema (draft 2020-12), field names as a manifest spells them."""
    schema = SequenceManifest.model_json_schema(by_alias=True)
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "$id": SCHEMA_ID,
            "title": "hsi-render sequence manifest", **schema}


def schema_text() -> str:
    """json_schema() as the committed file holds it: sorted keys, two-space indent, a final newline."""
    return json.dumps(json_schema(), indent=2, sort_keys=True, ensure_ascii=False) + "\n"


def _anchor(name):
    return name.lower()


def _type(node):
    """A schema node as a short type: links for models, `|` for unions, bounds in words."""
    if "$ref" in node:
        name = node["$ref"].rsplit("/", 1)[-1]
        return f"[{name}](#{_anchor(name)})"
    if "anyOf" in node:
        return " or ".join(_type(n) for n in node["anyOf"])
    if "enum" in node:
        return " or ".join(json.dumps(v) for v in node["enum"])
    if "const" in node:
        return json.dumps(node["const"])
    kind = node.get("type", "any")
    if kind == "array":
        if "prefixItems" in node:
            text = "[" + ", ".join(_type(n) for n in node["prefixItems"]) + "]"
        else:
            text = f"list of {_type(node.get('items', {}))}"
    elif kind == "object" and isinstance(node.get("additionalProperties"), dict):
        text = f"map to {_type(node['additionalProperties'])}"
    else:
        text = kind
    bounds = [f"{word} {node[key]}" for key, word in (("minimum", "≥"), ("exclusiveMinimum", ">"),
                                                      ("maximum", "≤"), ("exclusiveMaximum", "<"),
                                                      ("minItems", "at least"), ("maxItems", "at most"))
              if key in node]
    return text + (f" ({', '.join(bounds)})" if bounds else "")


def _cell(text):
    return str(text).replace("|", "\\|").replace("\n", " ")


def _model_section(name, node):
    lines = [f"## {name}", ""]
    if node.get("description"):
        lines += [" ".join(node["description"].split()), ""]
    lines += ["| field | type | default | description |", "|---|---|---|---|"]
    required = set(node.get("required", ()))
    for field, spec in node.get("properties", {}).items():
        default = "**required**" if field in required else (
            f"`{json.dumps(spec['default'])}`" if "default" in spec else "")
        lines.append(f"| `{field}` | {_cell(_type(spec))} | {_cell(default)} | {_cell(spec.get('description', ''))} |")
    return lines + [""]


def _models_in_order(schema):
    """The models as a reader meets them: the manifest first, then each one where it is first used."""
    defs, order, seen = schema.get("$defs", {}), [], set()

    def refs(node):
        if isinstance(node, dict):
            if "$ref" in node:
                yield node["$ref"].rsplit("/", 1)[-1]
            for value in node.values():
                yield from refs(value)
        elif isinstance(node, list):
            for value in node:
                yield from refs(value)

    queue = list(refs(schema.get("properties", {})))
    while queue:
        name = queue.pop(0)
        if name in seen:
            continue
        seen.add(name)
        order.append(name)
        queue += list(refs(defs[name].get("properties", {})))
    return [(name, defs[name]) for name in order]


def markdown_reference() -> str:
    """The manifest reference page (Markdown): one table per model of its fields, types, defaults
    and descriptions, generated from the same schema."""
    schema = json_schema()
    lines = ["# Manifest reference", "",
             "Generated from the schema the loader validates with (`hsi-render schema` prints it as",
             f"JSON Schema; the docs hold it as [`{SCHEMA_FILE}`]({SCHEMA_FILE})). Paths are relative to the",
             "manifest's folder; units are metres and seconds; the world is z up. No field takes NaN or",
             "infinity, and a field not listed is an error naming it.", ""]
    lines += _model_section("SequenceManifest", schema)
    for name, node in _models_in_order(schema):
        lines += _model_section(name, node)
    return "\n".join(lines)
