"""Scene YAML -> plain data: a safe loader that refuses duplicate keys, fast on big numeric lists.

Four layers, each giving the same data as the one below it, or handing over to it:
  * json: a scene written by json.dump (one line of JSON, which is YAML) read by json's C reader, its numbers
    as YAML 1.1 reads them, when no key repeats and no escape or tab leaves doubt;
  * rows: runs of block-sequence lines `- [number, ...]` (an explicit scene's atoms and
    bonds) are read with json (C speed) and the YAML parser sees one placeholder per run;
  * libyaml's C parser (yaml.CSafeLoader) where PyYAML was built with it;
  * PyYAML's pure-Python SafeLoader: the reference. Any error, or any doubt, is settled by
    re-reading the original text here, so errors read the same on every path.
"""
from __future__ import annotations

import gc
import json
import re
import secrets

import yaml


def _construct_mapping(loader, node, deep=False):
    seen = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        try:
            dup = key in seen
        except TypeError:
            raise yaml.constructor.ConstructorError(None, None, f"unhashable key {key!r}",
                                                    key_node.start_mark) from None
        if dup:
            raise yaml.constructor.ConstructorError(None, None, f"duplicate key {key!r}", key_node.start_mark)
        seen.add(key)
    return loader.construct_mapping(node, deep)


class UniqueKeyLoader(yaml.SafeLoader):
    """SafeLoader (no object construction from tags) that refuses duplicate keys."""


UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)

HAS_LIBYAML = hasattr(yaml, "CSafeLoader")
if HAS_LIBYAML:
    class CUniqueKeyLoader(yaml.CSafeLoader):
        """The same loader on libyaml's C parser (construction stays PyYAML's SafeConstructor)."""

    CUniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)
else:  # pragma: no cover - PyYAML built without libyaml
    CUniqueKeyLoader = None

# A number whose YAML 1.1 meaning (PyYAML's int / float resolvers) equals json's reading of it:
# decimal ints without leading zeros, decimal floats with digits on both sides of the point and a
# signed exponent. Anything else (1e5 is a string in YAML 1.1, 010 is octal, .5, 1_000) is left to YAML.
# Among the candidates' characters json accepts exactly these numbers, except exponents after no
# point or without a sign (1e5, 1.5e5 are strings in YAML 1.1), which leave a run to YAML (_yaml_exponents).
_FRACTION_EXP = re.compile(r"\.[0-9]+[eE]")
_ROWS = re.compile(r"^( *)- \[[-+0-9., eE]*\] *(?:\n\1- \[[-+0-9., eE]*\] *)*$", re.MULTILINE)  # candidates
# yaml.safe_dump's block style: each row `- - a` then `  - b` lines, at one indent
_BLOCK_ROWS = re.compile(r"^( *)- - [-+0-9.eE]+ *(?:\n\1(?:- |  )- [-+0-9.eE]+ *)*$", re.MULTILINE)
_SIGNIFICANT = re.compile(r"^( *)([^ \n#])", re.MULTILINE)  # the next line that is neither blank nor a comment
MIN_ROWS = 8  # shorter runs are left to the YAML parser (no gain)
# a JSON float literal that YAML 1.1 reads as a float too: a point, and a signed exponent if any
_YAML_FLOAT = re.compile(r"^-?[0-9]+\.[0-9]*(?:[eE][-+][0-9]+)?$")
_PREFIX = "atom_previz_rows_"


def _yaml_exponents(block: str) -> bool:
    """Every exponent in block follows digits after a point and has a sign, as YAML 1.1 floats need."""
    e = block.count("e") + block.count("E")
    return e == 0 or (sum(block.count(x + s) for x in "eE" for s in "+-") == e
                      and len(_FRACTION_EXP.findall(block)) == e)


def _flow_json(block: str, indent: str) -> str:
    """A run of flow rows `- [a, b]` as one JSON array."""
    return "[" + block.strip()[2:].replace(f"\n{indent}- ", ",") + "]"


def _block_json(block: str, indent: str) -> str:
    """A run of block rows (`- - a`, `  - b`) as one JSON array of arrays."""
    body = block.strip()[4:].replace(f"\n{indent}- - ", "],[").replace(f"\n{indent}  - ", ",")
    return "[[" + body + "]]"


def _replace_rows(text: str):
    """-> (text with each run of rows replaced by `- TOKEN` and blank lines, {TOKEN: rows}), or None."""
    if _PREFIX in text or any(c in text for c in "\r\x85\u2028\u2029\t"):
        return None  # line breaks YAML counts that str.split does not, or a token clash: no fast path
    salt = secrets.token_hex(6)
    parts, rows, pos = [], {}, 0
    runs = [(m, _flow_json) for m in _ROWS.finditer(text)]
    if "- - " in text:
        runs = sorted(runs + [(m, _block_json) for m in _BLOCK_ROWS.finditer(text)], key=lambda r: r[0].start())
    for m, to_json in runs:
        block = m.group(0)
        newlines = block.count("\n")
        if newlines + 1 < MIN_ROWS:
            continue
        indent = len(m.group(1))
        nxt = _SIGNIFICANT.search(text, m.end() + 1) if m.end() < len(text) else None
        if nxt is not None and len(nxt.group(1)) > indent:
            continue  # a more indented line after the run: YAML reads it differently from a placeholder
        if not _yaml_exponents(block):
            continue
        token = f"{_PREFIX}{salt}_{len(rows)}"
        try:
            rows[token] = json.loads(to_json(block, m.group(1)))
        except ValueError:  # not numbers as both json and YAML read them (1.2.3, 01, [1,]): left to YAML
            continue
        parts += [text[pos:m.start()], f"{m.group(1)}- {token}", "\n" * newlines]
        pos = m.end()
    if not rows:
        return None
    parts.append(text[pos:])
    return "".join(parts), rows


def _put_rows(data, rows: dict) -> bool:
    """Splice each run back where its token stands; False if a token is anywhere but a list item."""
    found = 0
    seen = set()
    stack = [data]
    while stack:
        node = stack.pop()
        if id(node) in seen:
            continue
        seen.add(id(node))
        if isinstance(node, dict):
            for k, v in node.items():
                if isinstance(k, str) and _PREFIX in k:
                    return False
                stack.append(k)
                stack.append(v)
        elif isinstance(node, list):
            spots = []
            for j, item in enumerate(node):
                if isinstance(item, str):
                    if item in rows:
                        spots.append(j)
                    elif _PREFIX in item:
                        return False
                elif isinstance(item, (list, dict, tuple, set, frozenset)):
                    stack.append(item)
            for j in reversed(spots):
                node[j:j + 1] = rows[node[j]]
                found += 1
        elif isinstance(node, (tuple, set, frozenset)):
            for item in node:
                if isinstance(item, str) and _PREFIX in item:
                    return False
                stack.append(item)
        elif isinstance(node, str) and _PREFIX in node:
            return False
    return found == len(rows)


def parse(text: str, c: bool = True, rows: bool = True):
    """The scene's data, as PyYAML's pure-Python UniqueKeyLoader reads it; raises what that raises.

    c and rows choose the fast layers (both on by default); tests turn them off to compare.
    """
    enabled = gc.isenabled()
    gc.disable()  # millions of new lists, none cyclic: the collector's passes over them grow with the scene
    try:
        return _parse(text, c, rows)
    finally:
        if enabled:
            gc.enable()


class _NotYaml11(ValueError):
    """The JSON text holds something YAML 1.1 reads otherwise (or a duplicate key): the YAML path decides."""


def _json_object(pairs):
    out = dict(pairs)
    if len(out) != len(pairs):
        raise _NotYaml11("duplicate key")
    return out


def _json_float(literal: str) -> float | str:
    """A JSON number with a point or an exponent, as YAML 1.1 reads it: a float, or (1e5, -7e-05: no point,
    or an unsigned exponent) the string as written."""
    return float(literal) if _YAML_FLOAT.match(literal) else literal


def _json_constant(name: str):
    raise _NotYaml11(name)  # NaN, Infinity: strings in YAML


def json_scene(text: str):
    """A scene written by json.dump (JSON is YAML): json's C reader, numbers read as YAML 1.1 reads them;
    None when in doubt (then the YAML path reads it and words any error)."""
    if not text.lstrip().startswith("{") or any(c in text for c in "\t\r\x85\u2028\u2029") or "\\u" in text:
        return None  # tabs and line breaks YAML treats otherwise; \u escapes (surrogate pairs) left to YAML
    try:
        return json.loads(text, object_pairs_hook=_json_object, parse_float=_json_float,
                          parse_constant=_json_constant)
    except (ValueError, RecursionError):
        return None


def _parse(text: str, c: bool, rows: bool):
    if rows:
        data = json_scene(text)
        if data is not None:
            return data
    # libyaml takes a tab where the reference refuses one (after `{`, say): such a text is the reference's
    loader = CUniqueKeyLoader if c and HAS_LIBYAML and "\t" not in text else UniqueKeyLoader
    if loader is UniqueKeyLoader and not rows:
        return yaml.load(text, Loader=UniqueKeyLoader)  # noqa: S506 - a SafeLoader subclass
    replaced = _replace_rows(text) if rows else None
    try:
        if replaced is None:
            return yaml.load(text, Loader=loader)  # noqa: S506 - a SafeLoader subclass
        data = yaml.load(replaced[0], Loader=loader)  # noqa: S506 - a SafeLoader subclass
        if _put_rows(data, replaced[1]):
            return data
    except (yaml.YAMLError, RecursionError):
        pass
    return yaml.load(text, Loader=UniqueKeyLoader)  # noqa: S506 - the reference, and its error message
