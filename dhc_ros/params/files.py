"""ROS parameter files (`--params-file`) read without ROS, matched to a node as rcl matches them.

A file maps node names to `ros__parameters`. A name is a fully qualified node name
(`/robot1/tracker_node`; a bare `tracker_node` means `/tracker_node`) in which `*` stands for
one name token and `**` for any number of them: `/**` applies to every node, whatever its
namespace or name, which is how the shipped config/*.yaml are keyed. Sections are applied in
the order they appear, file after file, so a later value wins (rcl's rule).
"""

from __future__ import annotations

import re
from pathlib import Path

__all__ = ['ParameterFileError', 'load_parameter_files', 'overrides_for', 'pattern_matches']


class ParameterFileError(ValueError):
    """A parameter file that is missing, not YAML or not in the ROS format (names the file)."""


def load_parameter_files(paths) -> list[tuple[str, dict]]:
    """(node pattern, {parameter: value}) for each section of the files, in order.

    Nested mappings under ros__parameters become dotted names, as rclpy reads them.

    Raises:
        ParameterFileError: naming the file and what is wrong with it.
    """
    import yaml

    sections: list[tuple[str, dict]] = []
    for path in paths:
        p = Path(path)
        if not p.is_file():
            raise ParameterFileError(f'parameter file {p} does not exist')
        try:
            doc = yaml.safe_load(p.read_text())
        except (yaml.YAMLError, UnicodeDecodeError) as exc:
            raise ParameterFileError(f'parameter file {p} is not valid YAML: {exc}') from exc
        if not isinstance(doc, dict) or not doc:
            raise ParameterFileError(f'parameter file {p} is not a ROS parameter file '
                                     '(expected /**: ros__parameters: ...)')
        for node, body in doc.items():
            if not isinstance(body, dict) or not isinstance(body.get('ros__parameters'), dict):
                raise ParameterFileError(f'parameter file {p}: {node!r} has no ros__parameters mapping')
            flat: dict = {}
            _flatten(body['ros__parameters'], '', flat)
            sections.append((str(node), flat))
    return sections


def _flatten(d: dict, prefix: str, out: dict) -> None:
    for k, v in d.items():
        if isinstance(v, dict):
            _flatten(v, f'{prefix}{k}.', out)
        else:
            out[f'{prefix}{k}'] = v


def pattern_matches(pattern: str, node_fqn: str) -> bool:
    """Whether a parameter file's node name applies to the node `node_fqn` ('/ns/name')."""
    tokens = pattern.strip('/').split('/')
    parts = []
    for tok in tokens:
        if tok == '**':
            parts.append(r'(?:/[^/]+)*')
        else:
            parts.append('/' + '[^/]+'.join(re.escape(s) for s in tok.split('*')))
    return re.fullmatch(''.join(parts), node_fqn) is not None


def overrides_for(node_fqn: str, sections: list[tuple[str, dict]]) -> dict:
    """The values the sections give the node `node_fqn`, later sections winning."""
    out: dict = {}
    for pattern, values in sections:
        if pattern_matches(pattern, node_fqn):
            out.update(values)
    return out
