"""ROS 2 message definitions (``ros2msg`` schema text) built from the installed ``.msg`` files.

The text is what rosbag2 stores in a ROS 2 MCAP schema: the type's own ``.msg`` file,
then every type it depends on (recursively, each once), each preceded by a line of 80
``=`` and ``MSG: pkg/Type``. Dependencies are visited depth-first in sorted order per
file, as rosbag2's ``LocalMessageDefinitionSource`` does, so the text matches rosbag2's
byte for byte. The ``.msg`` files live under ``<prefix>/share/<pkg>/msg/``; prefixes come
from the ament index (``AMENT_PREFIX_PATH``) unless explicit share folders are given.
"""
from __future__ import annotations

import importlib
import re
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

DELIMITER = "=" * 80 + "\n"

# Built-in field types that need no definition (rosbag2's list plus wstring, which
# rosbag2 forgets and would look up as a message).
PRIMITIVE_TYPES = frozenset(
    {
        "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
        "int32", "uint32", "int64", "uint64", "string", "wstring",
    }
)

# Longest chain of nested types accepted before a definition is taken as circular.
MAX_DEPTH = 50

_NAME = r"[A-Za-z][A-Za-z0-9_]*"
_TYPE_RE = re.compile(rf"^({_NAME})/(?:({_NAME})/)?({_NAME})$")
# First token of a field or constant line: the type, optionally bounded (string<=N) or
# an array ([], [N], [<=N]).
_FIELD_TYPE_RE = re.compile(r"^\s*([A-Za-z0-9_/]+)(?:<=\d+)?(?:\[[^\]]*\])?\s")


class SchemaNotFoundError(LookupError):
    """No ``.msg`` definition could be found for a type (or one of its dependencies)."""


def split_type_name(type_name: str) -> tuple[str, str, str]:
    """``'pkg/msg/Type'`` or ``'pkg/Type'`` -> ``('pkg', 'msg', 'Type')``."""
    match = _TYPE_RE.match(type_name.strip())
    if not match:
        raise SchemaNotFoundError(
            f"type name {type_name!r} is not of the form 'package/msg/Type' or 'package/Type'"
        )
    package, interface, name = match.groups()
    return package, interface or "msg", name


def msg_dependencies(text: str, package: str) -> list[str]:
    """Message types a ``.msg`` text refers to, as sorted unique ``'pkg/Type'`` names.

    Types without a package refer to the file's own package; ``pkg/msg/Type`` is
    normalised to ``pkg/Type``. Comments, blank lines and primitive types are ignored.
    """
    deps: set[str] = set()
    for raw_line in text.splitlines():
        line = raw_line.split("#", 1)[0]
        if not line.strip():
            continue
        match = _FIELD_TYPE_RE.match(line + " ")
        if not match:
            continue
        field_type = match.group(1)
        if field_type in PRIMITIVE_TYPES:
            continue
        if "/" in field_type:
            dep_package, _, name = split_type_name(field_type)
        else:
            dep_package, name = package, field_type
        deps.add(f"{dep_package}/{name}")
    return sorted(deps)


def ament_share_lookup(package: str) -> Path:
    """Share folder of an installed package, through the ament index."""
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

    try:
        return Path(get_package_share_directory(package))
    except (PackageNotFoundError, LookupError, ValueError) as exc:
        raise SchemaNotFoundError(f"package '{package}' is not installed in the ament index") from exc


class MessageDefinitionSource:
    """Builds and caches full ``ros2msg`` definitions of message types.

    ``share_dirs`` (``{package: share folder}``) or ``share_lookup`` replace the ament
    index, e.g. in tests; by default packages are found with ament_index_python.
    """

    def __init__(
        self,
        share_dirs: dict[str, Path | str] | None = None,
        share_lookup: Callable[[str], Path] | None = None,
    ) -> None:
        self._share_dirs = {k: Path(v) for k, v in (share_dirs or {}).items()}
        self._share_lookup = share_lookup or ament_share_lookup
        self._texts: dict[str, str] = {}
        self._definitions: dict[str, str] = {}

    def _share_dir(self, package: str) -> Path:
        if package in self._share_dirs:
            return self._share_dirs[package]
        return self._share_lookup(package)

    def msg_text(self, type_name: str) -> str:
        """Contents of the type's ``.msg`` file."""
        package, interface, name = split_type_name(type_name)
        key = f"{package}/{interface}/{name}"
        if key not in self._texts:
            path = self._share_dir(package) / interface / f"{name}.msg"
            try:
                self._texts[key] = path.read_text(encoding="utf-8")
            except FileNotFoundError as exc:
                raise SchemaNotFoundError(f"no definition for '{key}': {path} does not exist") from exc
            except (OSError, UnicodeDecodeError) as exc:
                raise SchemaNotFoundError(f"cannot read the definition of '{key}' from {path}: {exc}") from exc
        return self._texts[key]

    def full_text(self, type_name: str) -> str:
        """The type's ``.msg`` text followed by each dependency (rosbag2's layout)."""
        package, interface, name = split_type_name(type_name)
        key = f"{package}/{interface}/{name}"
        if key in self._definitions:
            return self._definitions[key]
        seen: set[str] = set()

        def append(type_key: str, depth: int, trail: tuple[str, ...]) -> str:
            if depth <= 0:
                raise SchemaNotFoundError(
                    f"definition of '{key}' nests deeper than {MAX_DEPTH} levels: " + " -> ".join(trail)
                )
            text = self.msg_text(type_key)
            dep_package = split_type_name(type_key)[0]
            parts = [text]
            for dep in msg_dependencies(text, dep_package):
                if dep in seen:
                    continue
                seen.add(dep)
                try:
                    body = append(dep, depth - 1, trail + (dep,))
                except SchemaNotFoundError as exc:
                    raise SchemaNotFoundError(f"'{key}' depends on '{dep}': {exc}") from exc
                parts.append("\n" + DELIMITER + f"MSG: {dep}\n" + body)
            return "".join(parts)

        definition = append(key, MAX_DEPTH, (key,))
        self._definitions[key] = definition
        return definition


def normalize_type_name(type_name: str) -> str:
    """``'pkg/Type'`` or ``'pkg/msg/Type'`` -> ``'pkg/msg/Type'`` (the schema name)."""
    package, interface, name = split_type_name(type_name)
    return f"{package}/{interface}/{name}"


def definition_types(definition: str, root_type: str) -> list[str]:
    """Types a full definition text carries, root first (``pkg/msg/Type`` names)."""
    names = [normalize_type_name(root_type)]
    names.extend(
        normalize_type_name(line[5:].strip())
        for line in definition.splitlines()
        if line.startswith("MSG: ")
    )
    return names


def build_message_definition(type_name: str, share_dirs: Iterable[tuple[str, Path]] | None = None) -> str:
    """One-shot helper: the full ``ros2msg`` definition of ``type_name``."""
    return MessageDefinitionSource(dict(share_dirs) if share_dirs else None).full_text(type_name)


def import_message_type(type_name: str) -> Any:
    """Python class of ``pkg/msg/Type`` (needed for its type support, even when raw)."""
    package, interface, name = split_type_name(type_name)
    module = importlib.import_module(f"{package}.{interface}")
    try:
        return getattr(module, name)
    except AttributeError as exc:
        raise ImportError(f"module {package}.{interface} has no type {name}") from exc
