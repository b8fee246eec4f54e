"""ros2msg schema texts and RIHS01 type hashes exactly as rosbag2 (Jazzy) stores them.

rosbag2's LocalMessageDefinitionSource (rosbag2_cpp, jazzy) builds a schema from the
installed .msg files: the root type's file text verbatim (comments and final newline
kept), then, depth first, for each dependency not seen before anywhere in the text: a
newline, a line of 80 '=', a line `MSG: <dependency as written in the .msg>`, and that
dependency's text followed by its own unseen dependencies. Each file's dependencies are
taken in sorted order (a std::set), so this module does the same.
"""
import functools
import json
import os
import re
import sys
from pathlib import Path

SCHEMA_ENCODING = "ros2msg"
DEFINITION_DELIMITER = "=" * 80

# rosbag2's list lacks "wstring" (it then falls back to an IDL schema); a wstring field is
# treated here as the primitive it is.
PRIMITIVE_TYPES = frozenset(
    {
        "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
        "int32", "uint32", "int64", "uint64", "string", "wstring",
    }
)

# The first word of a field or constant line, with an optional array suffix; the same
# lines rosbag2's MSG_FIELD_TYPE_REGEX picks up (comment lines start with '#').
_FIELD_TYPE = re.compile(r"^[ \t]*([A-Za-z0-9_/]+)(?:\[[^\]]*\])?\s", re.MULTILINE)


def interface_prefixes() -> tuple[Path, ...]:
    """Install prefixes to search for share/<pkg>/msg: AMENT_PREFIX_PATH, then this venv."""
    entries = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    entries.append(sys.prefix)
    return tuple(dict.fromkeys(Path(p) for p in entries))


def split_type_name(type_name: str) -> tuple[str, str, str]:
    """('pkg', 'msg', 'Type') from 'pkg/msg/Type' or 'pkg/Type' (the form .msg files use)."""
    parts = type_name.split("/")
    if len(parts) == 2:
        return parts[0], "msg", parts[1]
    if len(parts) == 3:
        return parts[0], parts[1], parts[2]
    raise ValueError(f"not a ROS interface type name: {type_name!r}")


def interface_file(type_name: str, suffix: str) -> Path:
    """The installed share/<pkg>/<ns>/<Type><suffix> file of the first prefix that has it."""
    package, namespace, name = split_type_name(type_name)
    relative = Path("share", package, namespace, name + suffix)
    for prefix in interface_prefixes():
        if (prefix / relative).is_file():
            return prefix / relative
    searched = ", ".join(str(p) for p in interface_prefixes())
    raise FileNotFoundError(f"{relative} not found under any prefix ({searched})")


def definition_dependencies(text: str, package: str) -> list[str]:
    """Non-primitive field types of one .msg text, package-qualified, sorted like rosbag2."""
    found = set()
    for match in _FIELD_TYPE.finditer(text):
        field_type = match.group(1)
        if field_type in PRIMITIVE_TYPES:
            continue
        found.add(field_type if "/" in field_type else f"{package}/{field_type}")
    return sorted(found)


@functools.cache
def _msg_text(type_name: str) -> str:
    return interface_file(type_name, ".msg").read_text(encoding="utf-8")


@functools.cache
def message_definition(type_name: str) -> str:
    """The complete ros2msg schema rosbag2 writes for `type_name` ('pkg/msg/Type')."""
    seen: set[str] = set()

    def expand(name: str) -> str:
        text = _msg_text(name)
        parts = [text]
        for dependency in definition_dependencies(text, split_type_name(name)[0]):
            if dependency not in seen:
                seen.add(dependency)
                parts.append(f"\n{DEFINITION_DELIMITER}\nMSG: {dependency}\n")
                parts.append(expand(dependency))
        return "".join(parts)

    return expand(type_name)


@functools.cache
def type_description_hash(type_name: str) -> str:
    """The RIHS01 hash of the type, from the type description .json shipped beside its .msg."""
    package, namespace, name = split_type_name(type_name)
    canonical = f"{package}/{namespace}/{name}"
    description = json.loads(interface_file(type_name, ".json").read_text(encoding="utf-8"))
    for entry in description["type_hashes"]:
        if entry["type_name"] == canonical:
            return entry["hash_string"]
    raise KeyError(f"no hash for {canonical} in its type description")
