"""Reading a YAML configuration file: a mapping, UTF-8, each key once.

PyYAML keeps the last of two equal keys in a mapping without a word; a config that sets
``ppo.learning_rate`` twice would run with whichever came last. Here a repeated key is an
error naming it and its line.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml


class _UniqueKeyLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that refuses a key given twice in one mapping."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        """The mapping, after checking that no key repeats."""
        seen: set[Any] = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)  # type: ignore[no-untyped-call]
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"key {key!r} given twice (line {key_node.start_mark.line + 1})",
                    key_node.start_mark)
            seen.add(key)
        return super().construct_mapping(node, deep=deep)


def read_yaml_mapping(path: str | Path) -> dict[str, Any]:
    """The mapping in a YAML file (an empty file: ``{}``).

    Raises:
        ValueError: naming the file, for one that cannot be read, is not UTF-8, is not
            YAML, repeats a key, or holds something other than a mapping.
    """
    try:
        data = yaml.load(Path(path).read_text(encoding="utf-8"),  # noqa: S506 (a SafeLoader)
                         Loader=_UniqueKeyLoader) or {}
    except UnicodeDecodeError as exc:  # a binary file: the codec's message has no path
        raise ValueError(f"config {path}: is not UTF-8 text (byte {exc.start}); a config is "
                         f"a YAML file") from exc
    except (OSError, yaml.YAMLError) as exc:
        raise ValueError(f"config {path}: cannot read ({exc})") from exc
    if not isinstance(data, dict):
        raise ValueError(f"config {path}: must be a mapping of fields")
    return data
