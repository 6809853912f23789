"""Dynamic DDS reader histories for the recorder's own process (Fast DDS XML profile).

rmw_fastrtps gives every DataReader a preallocated, growable history: after a burst the
recorder fell behind on (a flood, a stall of the machine) its sample pools keep their
high-water mark for the life of the process.  With Fast DDS's ``DYNAMIC`` history memory a
sample's memory is freed once it is taken, and the recorder's ``malloc_trim`` returns it to
the system.  rmw_fastrtps lets an XML profile set that only with
``RMW_FASTRTPS_USE_QOS_FROM_XML=1``, which also stops it from setting the endpoints'
publication mode, data sharing and the discovery histories: the profile written here sets
those back to rmw_fastrtps's own choices.  It is merged into the user's profile file, if
any, and not applied at all where that could change a setting of the user's.  Only the
recorder executable uses it, before rclpy starts.  docs/recording.md, "Memory".
"""

from __future__ import annotations

import os
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

#: Environment variable naming the Fast DDS XML profiles file (the only name Fast DDS 2.x,
#: i.e. ROS 2 Jazzy, reads).
PROFILES_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"
#: The profile file Fast DDS loads from the working directory when PROFILES_ENV is unset.
WORKING_DIRECTORY_PROFILES = "DEFAULT_FASTRTPS_PROFILES.xml"
#: rmw_fastrtps takes endpoint settings from XML only with this variable set to "1".
USE_XML_ENV = "RMW_FASTRTPS_USE_QOS_FROM_XML"
#: rmw_fastrtps's publication mode variable (read by rmw_fastrtps only without USE_XML_ENV).
PUBLICATION_MODE_ENV = "RMW_FASTRTPS_PUBLICATION_MODE"
#: The middleware the profile is for (an unset RMW_IMPLEMENTATION means Fast DDS in Jazzy).
FASTDDS_RMWS = ("rmw_fastrtps_cpp", "rmw_fastrtps_dynamic_cpp")
#: The XML namespace of Fast DDS profiles.
NAMESPACE = "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"
#: Profile elements that configure endpoints: a file with any of them is the user's to keep.
ENDPOINT_PROFILES = ("data_writer", "data_reader", "publisher", "subscriber")
#: Memory policy of the recorder's reader histories (freed per sample) and, as rmw_fastrtps
#: sets them, of its writers and of the discovery endpoints.
READER_MEMORY, MIDDLEWARE_MEMORY = "DYNAMIC", "PREALLOCATED_WITH_REALLOC"
#: How the recorder's log names the profile's effect (the first words of its line).
DYNAMIC_HISTORY = "DDS reader histories: dynamic"
#: Prefix of the written profile file's name.
FILE_PREFIX = "viscobeam-recorder-fastdds-"


@dataclass(frozen=True)
class ProfileChoice:
    """What :func:`dynamic_history_environment` decided.

    Attributes
    ----------
    updates : dict of str to str
        Environment variables to set before rclpy starts (empty: nothing applied).
    path : pathlib.Path or None
        The profile file written (to be removed once the participant exists).
    reason : str
        One line for the log: what is applied, or why not.
    """

    updates: dict
    path: Path | None
    reason: str


def _local(tag: str) -> str:
    return tag.rsplit("}", 1)[-1]


def _child(parent: ET.Element, name: str, ns: str) -> ET.Element:
    """The first child ``name`` of ``parent`` (made if missing)."""
    for child in parent:
        if _local(child.tag) == name:
            return child
    return ET.SubElement(parent, ns + name)


def _text(parent: ET.Element, path: tuple[str, ...], value: str, ns: str) -> None:
    """``parent/path[0]/.../path[-1]`` holds ``value``, unless the last element is set."""
    node = parent
    for name in path[:-1]:
        node = _child(node, name, ns)
    if not any(_local(c.tag) == path[-1] for c in node):
        ET.SubElement(node, ns + path[-1]).text = value


def _is_default(element: ET.Element) -> bool:
    return element.get("is_default_profile", "").strip().lower() == "true"


def merged_profiles(base: ET.Element | None, publication_mode: str) -> ET.Element:
    """The profile document: ``base`` (the user's, not modified) with the recorder's
    default data_writer and data_reader profiles and the discovery histories rmw_fastrtps
    would set; ``publication_mode`` is ``SYNCHRONOUS`` or ``ASYNCHRONOUS``."""
    if base is None:
        root = ET.Element(f"{{{NAMESPACE}}}dds")
    else:
        root = ET.fromstring(ET.tostring(base))
    ns = root.tag[:root.tag.index("}") + 1] if root.tag.startswith("{") else ""
    profiles = root if _local(root.tag) == "profiles" else _child(root, "profiles", ns)
    participant = next((p for p in profiles if _local(p.tag) == "participant"
                        and _is_default(p)), None)
    if participant is None:
        participant = ET.SubElement(profiles, ns + "participant",
                                    profile_name="viscobeam_recorder_participant",
                                    is_default_profile="true")
    for side in ("readerHistoryMemoryPolicy", "writerHistoryMemoryPolicy"):
        _text(participant, ("rtps", "builtin", side), MIDDLEWARE_MEMORY, ns)
    for tag, memory in (("data_writer", MIDDLEWARE_MEMORY), ("data_reader", READER_MEMORY)):
        endpoint = ET.SubElement(profiles, ns + tag, profile_name=f"viscobeam_recorder_{tag}",
                                 is_default_profile="true")
        qos = ET.SubElement(endpoint, ns + "qos")
        if tag == "data_writer":
            _text(qos, ("publishMode", "kind"), publication_mode, ns)
        _text(qos, ("data_sharing", "kind"), "OFF", ns)
        ET.SubElement(endpoint, ns + "historyMemoryPolicy").text = memory
    return root


def _user_profiles(environ: Mapping[str, str], cwd: Path) -> tuple[Path | None, str | None]:
    """The profile file Fast DDS would load, and why it cannot be merged (or None)."""
    named = environ.get(PROFILES_ENV, "")
    path = Path(named) if named else cwd / WORKING_DIRECTORY_PROFILES
    if not named and not path.is_file():
        return None, None
    if not path.is_file():
        return path, f"{PROFILES_ENV} names no readable file ({named})"
    return path, None


def dynamic_history_environment(environ: Mapping[str, str] | None = None,
                                cwd: Path | None = None,
                                directory: str | None = None) -> ProfileChoice:
    """Write the recorder's profile and return the environment that applies it.

    Nothing is applied (``updates`` empty, ``reason`` says why) if the middleware is not
    Fast DDS, if ``RMW_FASTRTPS_USE_QOS_FROM_XML`` is already set (the user configures
    endpoints from XML), or if the user's profile file does not parse or configures
    endpoints itself.

    Parameters
    ----------
    environ : mapping, optional
        The environment (default ``os.environ``).
    cwd : pathlib.Path, optional
        Working directory, where Fast DDS finds ``DEFAULT_FASTRTPS_PROFILES.xml``.
    directory : str, optional
        Where the profile file is written (default: the system's temporary directory).
    """
    environ = os.environ if environ is None else environ
    cwd = Path.cwd() if cwd is None else cwd
    keep = "DDS reader histories: rmw_fastrtps's preallocated ones"
    rmw = environ.get("RMW_IMPLEMENTATION", "")
    if rmw and rmw not in FASTDDS_RMWS:
        return ProfileChoice({}, None, f"{keep} (RMW_IMPLEMENTATION is {rmw})")
    if USE_XML_ENV in environ:
        return ProfileChoice({}, None, f"{keep} ({USE_XML_ENV} is set by the user)")
    path, problem = _user_profiles(environ, cwd)
    if problem:
        return ProfileChoice({}, None, f"{keep} ({problem})")
    base = None
    if path is not None:
        try:
            base = ET.parse(path).getroot()
        except (ET.ParseError, OSError, UnicodeDecodeError) as exc:
            return ProfileChoice({}, None, f"{keep} ({path} does not parse: {exc})")
        own = sorted({_local(e.tag) for e in base.iter() if _local(e.tag) in ENDPOINT_PROFILES})
        if own:
            return ProfileChoice({}, None, f"{keep} ({path} configures {', '.join(own)})")
    mode = "ASYNCHRONOUS" if environ.get(PUBLICATION_MODE_ENV) == "ASYNCHRONOUS" \
        else "SYNCHRONOUS"
    root = merged_profiles(base, mode)
    if root.tag.startswith("{"):
        ET.register_namespace("", root.tag[1:root.tag.index("}")])
    try:
        fd, name = tempfile.mkstemp(prefix=FILE_PREFIX, suffix=".xml", dir=directory)
        with os.fdopen(fd, "wb") as fh:
            ET.ElementTree(root).write(fh, encoding="UTF-8", xml_declaration=True)
    except OSError as exc:  # e.g. a full or read-only temporary directory
        return ProfileChoice({}, None, f"{keep} (the profile could not be written: {exc})")
    merged = f", merged into {path}" if path is not None else ""
    return ProfileChoice({PROFILES_ENV: name, USE_XML_ENV: "1"}, Path(name),
                         f"{DYNAMIC_HISTORY} (freed once taken{merged})")
