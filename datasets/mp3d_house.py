"""MP3D semantics: levels, regions and objects of a Matterport3D `.house` file, per-face object ids of `_semantic.ply`.

In Habitat's MP3D layout each scan `X` is a folder holding `X.glb` (the render mesh),
`X.house` and `X_semantic.ply`. All three are z up in Matterport's frame (habitat-sim loads
them with gravity -z), so a `.glb` with a `.house` beside it loads z up
(`mesh_scene.resolve_up_axis`), and the house's coordinates are world coordinates.

The `.house` file is ASCII: a first line `ASCII 1.1`, then one record a line, fields separated
by spaces (field order from the Matterport3D house-file documentation, `data_organization.md`):

    H name label #images #panoramas #vertices #surfaces #segments #objects #categories #regions #portals #levels 0 0 0 0 0 xlo ylo zlo xhi yhi zhi 0 0 0 0 0
    L level_index #regions label px py pz xlo ylo zlo xhi yhi zhi 0 0 0 0 0
    R region_index level_index 0 0 label px py pz xlo ylo zlo xhi yhi zhi height 0 0 0 0
    S surface_index region_index 0 label px py pz nx ny nz xlo ylo zlo xhi yhi zhi 0 0 0 0 0
    V vertex_index surface_index label px py pz nx ny nz 0 0 0
    C category_index category_mapping_index category_mapping_name mpcat40_index mpcat40_name 0 0 0 0 0
    O object_index region_index category_index px py pz a0x a0y a0z a1x a1y a1z r0 r1 r2 0 0 0 0 0 0 0 0
    P portal_index region0_index region1_index label xlo ylo zlo xhi yhi zhi 0 0 0 0

Portals and panoramas share the letter `P`: the first `#portals` `P` records are portals, the
rest panoramas (skipped, as are `I` images and `E` segments).
Indices start at 0; -1 is "none". Category names write spaces as `#`.

What becomes of them (`mp3d_semantics`):

- levels -> `Floor`s, indexed from the lowest: a level's walking height is the median floor
  (`zlo`) of its regions, its storey height the gap to the next level (the top level: the
  median height of its regions);
- regions -> `Room`s (room id = region index) on their level's floor: the polygon of the
  region's floor surface (`S` and its `V` vertices, counter-clockwise), or its bounding box;
  the one-letter label becomes a room type (`REGION_ROOM_TYPES`); junk regions (`Z`) are no room;
- objects -> instances with id `object_index + 1` (0 is "unlabelled" here, while MP3D's
  object 0 is a real object; Habitat's semantic id of an object is its index, so an episode
  goal's `object_id` k is instance k + 1); the category is the object's mpcat40 name, whose
  names are those of MP3D ObjectNav's 21 categories ("chest_of_drawers", "tv_monitor", ...),
  through `hm3d_semantics.project_category`; its floor is its region's (else the floor under
  its box), its room its region;
- portals (where two regions meet: door openings and open-plan boundaries alike) -> `Door`s
  between their two rooms (`datasets/mp3d_portals.py`);
- `X_semantic.ply` (binary or ASCII PLY, `property int object_id` per face, as Habitat writes
  it) -> per-triangle instance ids, moved onto the render mesh's triangles by
  `hm3d_semantics.transfer_triangle_ids`. Open3D's PLY reader drops custom face properties,
  so `read_semantic_ply` reads the file itself.
"""

from __future__ import annotations

import logging
import statistics
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from aerrnav.datasets.hm3d_semantics import canonical_label, project_category, transfer_triangle_ids
from aerrnav.datasets.mp3d_portals import house_doors
from aerrnav.datasets.scene import Floor, InstanceInfo, Room, SceneFileError
from numpy.typing import NDArray

log = logging.getLogger(__name__)

HOUSE_HEADER = "ASCII 1.1"
INSTANCE_ID_OFFSET = 1  # instance id = MP3D object index + 1
JUNK_REGION = "Z"
UNLABELLED_CATEGORY = "void"  # an object without a category (mpcat40's index 0)

# Region label codes (Matterport3D house-file documentation) -> the documented room name.
REGION_LABELS: dict[str, str] = {
    "a": "bathroom", "b": "bedroom", "c": "closet", "d": "dining room", "e": "entryway/foyer/lobby",
    "f": "familyroom", "g": "garage", "h": "hallway", "i": "library", "j": "laundryroom/mudroom",
    "k": "kitchen", "l": "living room", "m": "meetingroom/conferenceroom", "n": "lounge", "o": "office",
    "p": "porch/terrace/deck/driveway", "r": "rec/game", "s": "stairs", "t": "toilet",
    "u": "utilityroom/toolroom", "v": "tv", "w": "workout/gym/exercise", "x": "outdoor", "y": "balcony",
    "z": "other room", "B": "bar", "C": "classroom", "D": "dining booth", "S": "spa/sauna", "Z": "junk",
    "-": "no label",
}  # fmt: skip
# Region label codes -> the project's room types (agent/priors.py, furniture_placement.ROOM_PRIORS);
# codes without a matching type keep a label of their own, which the priors read as unknown.
REGION_ROOM_TYPES: dict[str, str] = {
    "a": "bathroom", "t": "bathroom", "b": "bedroom", "d": "dining_room", "D": "dining_room",
    "f": "living_room", "l": "living_room", "n": "living_room", "h": "hallway", "j": "laundry",
    "u": "laundry", "k": "kitchen", "o": "office", "w": "gym", "c": "closet", "e": "entryway",
    "g": "garage", "i": "library", "m": "meeting_room", "p": "porch", "r": "rec_room", "s": "stairs",
    "v": "tv_room", "x": "outdoor", "y": "balcony", "z": "other_room", "B": "bar", "C": "classroom",
    "S": "spa", "Z": "junk", "-": "unknown",
}  # fmt: skip


@dataclass(frozen=True)
class HouseLevel:
    index: int
    label: str
    bbox_lo: tuple[float, float, float]  # m
    bbox_hi: tuple[float, float, float]  # m


@dataclass(frozen=True)
class HouseRegion:
    index: int
    level: int  # -1: none
    label: str  # one-letter code (REGION_LABELS)
    bbox_lo: tuple[float, float, float]  # m
    bbox_hi: tuple[float, float, float]  # m
    height_m: float


@dataclass(frozen=True)
class HouseCategory:
    index: int
    mapping_index: int
    raw_name: str  # category_mapping_name, '#' back to spaces
    mpcat40_index: int
    mpcat40_name: str


@dataclass(frozen=True)
class HouseObject:
    index: int
    region: int  # -1: none
    category: int  # -1: none
    center: tuple[float, float, float]  # m
    axis0: tuple[float, float, float]  # unit
    axis1: tuple[float, float, float]  # unit; axis2 = axis0 x axis1
    radii: tuple[float, float, float]  # m, half extents along the axes


@dataclass(frozen=True)
class HousePortal:
    index: int
    region0: int  # -1: none
    region1: int  # -1: none
    label: str
    bbox_lo: tuple[float, float, float]  # m
    bbox_hi: tuple[float, float, float]  # m


@dataclass
class House:
    """The records of a `.house` file that give floors, rooms, doors and objects, by index."""

    path: Path
    name: str
    levels: dict[int, HouseLevel] = field(default_factory=dict)
    regions: dict[int, HouseRegion] = field(default_factory=dict)
    categories: dict[int, HouseCategory] = field(default_factory=dict)
    objects: dict[int, HouseObject] = field(default_factory=dict)
    portals: dict[int, HousePortal] = field(default_factory=dict)
    surface_region: dict[int, int] = field(default_factory=dict)  # surface index -> region index
    surface_vertices: dict[int, list[tuple[float, float, float]]] = field(default_factory=dict)  # in file order


# ---------------------------------------------------------------- the .house file

_F, _I, _S = float, int, str
# Per record letter: the header count that numbers it, and the fields read (after the letter).
_RECORDS: dict[str, tuple[str, tuple[tuple[str, type], ...]]] = {
    "L": ("levels", (("level_index", _I), ("n_regions", _I), ("label", _S), ("px", _F), ("py", _F), ("pz", _F),
                     ("xlo", _F), ("ylo", _F), ("zlo", _F), ("xhi", _F), ("yhi", _F), ("zhi", _F))),
    "R": ("regions", (("region_index", _I), ("level_index", _I), ("zero0", _S), ("zero1", _S), ("label", _S),
                      ("px", _F), ("py", _F), ("pz", _F), ("xlo", _F), ("ylo", _F), ("zlo", _F),
                      ("xhi", _F), ("yhi", _F), ("zhi", _F), ("height", _F))),
    "S": ("surfaces", (("surface_index", _I), ("region_index", _I))),
    "V": ("vertices", (("vertex_index", _I), ("surface_index", _I), ("label", _S),
                       ("px", _F), ("py", _F), ("pz", _F))),
    "C": ("categories", (("category_index", _I), ("category_mapping_index", _I), ("category_mapping_name", _S),
                         ("mpcat40_index", _I), ("mpcat40_name", _S))),
    "O": ("objects", (("object_index", _I), ("region_index", _I), ("category_index", _I),
                      ("px", _F), ("py", _F), ("pz", _F), ("a0x", _F), ("a0y", _F), ("a0z", _F),
                      ("a1x", _F), ("a1y", _F), ("a1z", _F), ("r0", _F), ("r1", _F), ("r2", _F))),
    "P": ("portals", (("portal_index", _I), ("region0_index", _I), ("region1_index", _I), ("label", _S),
                      ("xlo", _F), ("ylo", _F), ("zlo", _F), ("xhi", _F), ("yhi", _F), ("zhi", _F))),
}  # fmt: skip
_HEADER_COUNTS = ("images", "panoramas", "vertices", "surfaces", "segments", "objects", "categories",
                  "regions", "portals", "levels")  # H fields 3..12, after name and label


def _record(tokens: list[str], spec: tuple[tuple[str, type], ...], where: str) -> dict[str, Any]:
    kind = tokens[0]
    if len(tokens) - 1 < len(spec):
        raise SceneFileError(f"{where}: {kind} record: {spec[len(tokens) - 1][0]}: missing "
                             f"(expected at least {len(spec)} fields, got {len(tokens) - 1}; truncated?)")
    values: dict[str, Any] = {}
    for (name, kind_of), token in zip(spec, tokens[1:], strict=False):
        try:
            values[name] = kind_of(token)
        except ValueError:
            expected = "an integer" if kind_of is int else "a number"
            raise SceneFileError(f"{where}: {kind} record: {name}: not {expected}: {token!r}") from None
        if kind_of is float and not np.isfinite(values[name]):
            raise SceneFileError(f"{where}: {kind} record: {name}: not finite: {token!r}")
    return values


def _xyz(v: dict[str, Any], prefix: str = "p") -> tuple[float, float, float]:
    return (v[f"{prefix}x"], v[f"{prefix}y"], v[f"{prefix}z"])


def _lo(v: dict[str, Any]) -> tuple[float, float, float]:
    return (v["xlo"], v["ylo"], v["zlo"])


def _hi(v: dict[str, Any]) -> tuple[float, float, float]:
    return (v["xhi"], v["yhi"], v["zhi"])


def read_house(path: Path) -> House:
    """Parse a `.house` file (module docstring). Raises `SceneFileError` naming the file, the
    line and the field for a wrong header line, a short or malformed record, an index out of
    order or a reference to a record that does not exist, and for fewer records than the
    `H` line announces (a truncated file)."""
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as err:
        raise SceneFileError(f"{path}: unreadable: {err}") from err
    if not lines or lines[0].strip() != HOUSE_HEADER:
        raise SceneFileError(f"{path}: line 1: expected {HOUSE_HEADER!r}, got {(lines or [''])[0][:40]!r}")
    house = House(path, path.stem)
    announced: dict[str, int] | None = None
    seen = dict.fromkeys(_HEADER_COUNTS, 0)
    for line_no, line in enumerate(lines[1:], start=2):
        tokens = line.split()
        if not tokens:
            continue
        where, kind = f"{path}: line {line_no}", tokens[0]
        if kind == "H":
            spec = (("name", _S), ("label", _S), *((f"#{n}", _I) for n in _HEADER_COUNTS))
            header = _record(tokens, spec, where)
            house.name = header["name"]
            announced = {n: header[f"#{n}"] for n in _HEADER_COUNTS}
            continue
        if kind not in _RECORDS:
            continue
        if announced is None:
            raise SceneFileError(f"{where}: {kind} record before the H (house) line")
        if kind == "P" and seen["portals"] >= announced["portals"]:
            continue  # a panorama
        if kind == "P" and len(tokens) > 1 and not tokens[1].lstrip("-").isdigit():
            raise SceneFileError(f"{where}: P record: H line announces {announced['portals']} portals, the file "
                                 f"has {seen['portals']} before its first panorama ({tokens[1]!r})")
        count_name, spec = _RECORDS[kind]
        v = _record(tokens, spec, where)
        index = v[spec[0][0]]
        if index != seen[count_name]:
            raise SceneFileError(f"{where}: {kind} record: {spec[0][0]}: expected {seen[count_name]} "
                                 f"(records are numbered in order), got {index}")
        seen[count_name] += 1
        _add_record(house, kind, v, where)
    if announced is None:
        raise SceneFileError(f"{path}: no H (house) line")
    for name in ("levels", "regions", "portals", "surfaces", "vertices", "categories", "objects"):
        if seen[name] != announced[name]:
            raise SceneFileError(f"{path}: H line announces {announced[name]} {name}, the file has {seen[name]}"
                                 + (" (truncated?)" if seen[name] < announced[name] else ""))
    return house


def _add_record(house: House, kind: str, v: dict[str, Any], where: str) -> None:
    """Store one parsed record, checking that what it refers to was defined above it."""

    def refers(name: str, table: dict[int, Any], value: int) -> None:
        if value != -1 and value not in table:
            raise SceneFileError(f"{where}: {kind} record: {name}: {value} is not defined above (nor -1)")

    if kind == "L":
        house.levels[v["level_index"]] = HouseLevel(v["level_index"], v["label"], _lo(v), _hi(v))
    elif kind == "R":
        refers("level_index", house.levels, v["level_index"])
        house.regions[v["region_index"]] = HouseRegion(v["region_index"], v["level_index"], v["label"], _lo(v),
                                                       _hi(v), v["height"])
    elif kind == "P":
        refers("region0_index", house.regions, v["region0_index"])
        refers("region1_index", house.regions, v["region1_index"])
        house.portals[v["portal_index"]] = HousePortal(v["portal_index"], v["region0_index"], v["region1_index"],
                                                       v["label"], _lo(v), _hi(v))
    elif kind == "S":
        refers("region_index", house.regions, v["region_index"])
        house.surface_region[v["surface_index"]] = v["region_index"]
    elif kind == "V":
        refers("surface_index", house.surface_region, v["surface_index"])
        house.surface_vertices.setdefault(v["surface_index"], []).append(_xyz(v))
    elif kind == "C":
        house.categories[v["category_index"]] = HouseCategory(
            v["category_index"], v["category_mapping_index"], v["category_mapping_name"].replace("#", " "),
            v["mpcat40_index"], v["mpcat40_name"].replace("#", " "))
    elif kind == "O":
        refers("region_index", house.regions, v["region_index"])
        refers("category_index", house.categories, v["category_index"])
        house.objects[v["object_index"]] = HouseObject(v["object_index"], v["region_index"], v["category_index"],
                                                       _xyz(v), _xyz(v, "a0"), _xyz(v, "a1"),
                                                       (v["r0"], v["r1"], v["r2"]))




# ---------------------------------------------------------------- house -> floors, rooms, instances (pure)


def region_room_type(label: str) -> str:
    """The project's room type of a region label code (`REGION_ROOM_TYPES`; an unknown code: "unknown")."""
    return REGION_ROOM_TYPES.get(label, "unknown")


def house_floors(house: House) -> tuple[list[Floor], dict[int, int]]:
    """(floors indexed from the lowest, level index -> floor index) of a house's levels.

    A level's walking height is the median `zlo` of its regions (junk regions aside), else its
    own box's `zlo`; its storey height is the gap to the next level up, the top level's the
    median `height` of its regions (else its box's height)."""
    heights: dict[int, float] = {}
    tops: dict[int, float] = {}
    for level in house.levels.values():
        regions = [r for r in house.regions.values() if r.level == level.index and r.label != JUNK_REGION]
        z_m = statistics.median(r.bbox_lo[2] for r in regions) if regions else level.bbox_lo[2]
        heights[level.index] = float(z_m)
        tall = [r.height_m for r in regions if r.height_m > 0]
        tops[level.index] = float(statistics.median(tall)) if tall else level.bbox_hi[2] - float(z_m)
    order = sorted(heights, key=lambda k: (heights[k], k))
    floors = []
    for rank, level_index in enumerate(order):
        above = heights[order[rank + 1]] - heights[level_index] if rank + 1 < len(order) else tops[level_index]
        floors.append(Floor(rank, heights[level_index], float(above)))
    return floors, {level_index: rank for rank, level_index in enumerate(order)}


def region_polygon(house: House, region: HouseRegion) -> tuple[tuple[float, float], ...]:
    """The region's floor outline in the ground plane, counter-clockwise: its largest surface
    polygon with three or more vertices, else its bounding box."""
    best: NDArray[np.float64] | None = None
    best_area = 0.0
    for surface, owner in house.surface_region.items():
        xy = np.array(house.surface_vertices.get(surface, []), dtype=np.float64).reshape(-1, 3)[:, :2]
        area = _signed_area(xy) if owner == region.index and len(xy) >= 3 else 0.0
        if abs(area) > best_area:
            best, best_area = (xy if area > 0 else xy[::-1]), abs(area)
    if best is None:
        (x0, y0, _), (x1, y1, _) = region.bbox_lo, region.bbox_hi
        best = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64)
    return tuple((round(float(x), 4), round(float(y), 4)) for x, y in best)


def _signed_area(xy: NDArray[np.float64]) -> float:
    x, y = xy[:, 0], xy[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def house_rooms(house: House, level_floor: dict[int, int], floors: list[Floor]) -> list[Room]:
    """One room per region (junk aside), room id = region index, on its level's floor (a region
    without a level: the floor under its box)."""
    rooms = []
    for region in sorted(house.regions.values(), key=lambda r: r.index):
        if region.label == JUNK_REGION:
            continue
        floor = level_floor.get(region.level, _floor_of_height(floors, region.bbox_lo[2]))
        rooms.append(Room(region.index, floor, region_room_type(region.label), region_polygon(house, region)))
    return rooms


def _floor_of_height(floors: list[Floor], z_m: float, tolerance_m: float = 0.5) -> int:
    """As `Scene.floor_of_height`: the highest floor at or below z + tolerance (0 without floors)."""
    below = [f for f in floors if f.z_m <= z_m + tolerance_m]
    return max(below, key=lambda f: f.z_m).index if below else 0


def obb_bottom_z(obj: HouseObject) -> float:
    """Lowest z (m) of an object's oriented box."""
    a0, a1 = np.asarray(obj.axis0, float), np.asarray(obj.axis1, float)
    axes_z = np.array([a0[2], a1[2], np.cross(a0, a1)[2]])
    return float(obj.center[2] - np.abs(axes_z) @ np.asarray(obj.radii, float))


def house_instances(house: House, level_floor: dict[int, int], floors: list[Floor]) -> dict[int, InstanceInfo]:
    """Instances by id (`object_index + 1`): mpcat40 category as a project category, the floor of
    the object's region (else the floor under its box), its region as room (none for junk), and
    the name `<raw category>_<object index>`."""
    instances = {}
    for obj in house.objects.values():
        category = house.categories.get(obj.category)
        region = house.regions.get(obj.region)
        floor: int | None
        if region is not None and region.level in level_floor:
            floor = level_floor[region.level]
        else:
            floor = _floor_of_height(floors, obb_bottom_z(obj)) if floors else None
        room = region.index if region is not None and region.label != JUNK_REGION else None
        mpcat40 = project_category(category.mpcat40_name) if category else UNLABELLED_CATEGORY
        raw = canonical_label(category.raw_name) if category else UNLABELLED_CATEGORY
        instances[obj.index + INSTANCE_ID_OFFSET] = InstanceInfo(mpcat40, floor, room, f"{raw}_{obj.index}")
    return instances


# ---------------------------------------------------------------- _semantic.ply

_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
              "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
              "float": "f4", "float32": "f4", "double": "f8", "float64": "f8"}  # fmt: skip
_PLY_FORMATS = {"binary_little_endian": "<", "binary_big_endian": ">", "ascii": "ascii"}
_FACE_INDEX_NAMES = ("vertex_indices", "vertex_index")


@dataclass(frozen=True)
class _PlyProperty:
    name: str
    dtype: str  # numpy type code, e.g. "i4"
    count_dtype: str | None = None  # for a list property: its count's type


@dataclass
class _PlyElement:
    name: str
    count: int
    properties: list[_PlyProperty] = field(default_factory=list)


def _ply_header(path: Path, data: bytes) -> tuple[str, list[_PlyElement], int]:
    """(format: "<", ">" or "ascii", elements, offset of the body) of a PLY file's bytes."""
    end = data.find(b"end_header")
    newline = data.find(b"\n", end)
    if not data.startswith(b"ply") or end < 0 or newline < 0:
        raise SceneFileError(f"{path}: not a PLY file (no 'ply' ... 'end_header' header)")
    try:
        lines = data[:end].decode("ascii").splitlines()
    except UnicodeDecodeError as err:
        raise SceneFileError(f"{path}: PLY header is not ASCII: {err}") from err
    fmt: str | None = None
    elements: list[_PlyElement] = []
    for line_no, line in enumerate(lines, start=1):
        tokens = line.split()
        where = f"{path}: header line {line_no}"
        if not tokens or tokens[0] in ("ply", "comment", "obj_info"):
            continue
        if tokens[0] == "format":
            if len(tokens) < 2 or tokens[1] not in _PLY_FORMATS:
                raise SceneFileError(f"{where}: format: expected one of {sorted(_PLY_FORMATS)}, got {line!r}")
            fmt = _PLY_FORMATS[tokens[1]]
        elif tokens[0] == "element":
            if len(tokens) != 3 or not tokens[2].isdigit():
                raise SceneFileError(f"{where}: element: expected 'element NAME COUNT', got {line!r}")
            elements.append(_PlyElement(tokens[1], int(tokens[2])))
        elif tokens[0] == "property":
            if not elements:
                raise SceneFileError(f"{where}: property before any element")
            if len(tokens) == 5 and tokens[1] == "list" and tokens[2] in _PLY_TYPES and tokens[3] in _PLY_TYPES:
                item, count = _PLY_TYPES[tokens[3]], _PLY_TYPES[tokens[2]]
                elements[-1].properties.append(_PlyProperty(tokens[4], item, count))
            elif len(tokens) == 3 and tokens[1] in _PLY_TYPES:
                elements[-1].properties.append(_PlyProperty(tokens[2], _PLY_TYPES[tokens[1]]))
            else:
                raise SceneFileError(f"{where}: property: expected 'property TYPE NAME' or "
                                     f"'property list TYPE TYPE NAME', got {line!r}")
        else:
            raise SceneFileError(f"{where}: unknown header keyword {tokens[0]!r}")
    if fmt is None:
        raise SceneFileError(f"{path}: PLY header has no format line")
    return fmt, elements, newline + 1


def _element_dtype(element: _PlyElement, endian: str, list_length: int) -> np.dtype:
    """Structured dtype of one record; list properties are taken to hold `list_length` items."""
    fields: list[tuple[Any, ...]] = []
    for prop in element.properties:
        if prop.count_dtype is not None:
            fields.append((f"{prop.name}__count", endian + prop.count_dtype))
            fields.append((prop.name, endian + prop.dtype, (list_length,)))
        else:
            fields.append((prop.name, endian + prop.dtype))
    return np.dtype(fields)


def _read_element(path: Path, fmt: str, element: _PlyElement, data: bytes, offset: int,
                  text_rows: list[list[str]] | None) -> tuple[np.ndarray, int]:
    """(records, next offset / next row) of one element; list properties must hold 3 items each."""
    has_list = any(p.count_dtype is not None for p in element.properties)
    dtype = _element_dtype(element, "<" if fmt == "ascii" else fmt, 3)
    if text_rows is not None:
        rows = text_rows[offset:offset + element.count]
        width = len(dtype.descr) + (2 * sum(p.count_dtype is not None for p in element.properties))
        if len(rows) < element.count:
            raise SceneFileError(f"{path}: truncated: {element.count} {element.name} records declared, "
                                 f"{len(rows)} present")
        for k, row in enumerate(rows):
            if len(row) != width:
                raise SceneFileError(f"{path}: {element.name} {k}: expected {width} values "
                                     f"(triangles only), got {len(row)}")
        try:
            flat = np.array(rows, dtype=np.float64).reshape(element.count, width)
        except ValueError as err:
            raise SceneFileError(f"{path}: {element.name}: not a number: {err}") from err
        records = np.zeros(element.count, dtype=dtype)
        column = 0
        for prop in element.properties:
            if prop.count_dtype is not None:
                records[f"{prop.name}__count"] = flat[:, column]
                records[prop.name] = flat[:, column + 1:column + 4]
                column += 4
            else:
                records[prop.name] = flat[:, column]
                column += 1
        end = offset + element.count
    else:
        size = element.count * dtype.itemsize
        if offset + size > len(data):
            held = (len(data) - offset) // dtype.itemsize
            raise SceneFileError(f"{path}: truncated: {element.count} {element.name} records declared, "
                                 f"{held} present")
        records = np.frombuffer(data, dtype=dtype, count=element.count, offset=offset)
        end = offset + size
    if has_list:
        for prop in element.properties:
            if prop.count_dtype is None:
                continue
            counts = records[f"{prop.name}__count"]
            bad = np.flatnonzero(counts != 3)
            if bad.size:
                first = int(bad[0])
                raise SceneFileError(f"{path}: {element.name} {first}: {prop.name} holds {int(counts[first])} "
                                     "items; only triangles are read")
    return records, end


def read_semantic_ply(path: Path) -> tuple[NDArray[np.float64], NDArray[np.int32], NDArray[np.int32]]:
    """(vertices (N,3), triangles (M,3), per-face `object_id` (M,)) of an MP3D `_semantic.ply`.

    Binary (either byte order) or ASCII PLY with a `vertex` element (`x`, `y`, `z`) and a
    `face` element of triangles (`vertex_indices`) with an integer `object_id` property.
    Raises `SceneFileError` for a bad header, a missing property, a face that is no triangle,
    fewer records than declared, or a face index outside the vertices."""
    try:
        data = path.read_bytes()
    except OSError as err:
        raise SceneFileError(f"{path}: unreadable: {err}") from err
    fmt, elements, offset = _ply_header(path, data)
    text_rows = None
    if fmt == "ascii":
        text_rows = [line.split() for line in data[offset:].decode("ascii", "replace").splitlines() if line.strip()]
    position = 0 if text_rows is not None else offset
    found: dict[str, np.ndarray] = {}
    for element in elements:
        records, position = _read_element(path, fmt, element, data, position, text_rows)
        found.setdefault(element.name, records)
        if "vertex" in found and "face" in found:
            break
    for name, needed in (("vertex", ("x", "y", "z")), ("face", ("object_id",))):
        if name not in found:
            raise SceneFileError(f"{path}: no '{name}' element")
        names = found[name].dtype.names or ()
        for prop in needed:
            if prop not in names:
                raise SceneFileError(f"{path}: {name} element: no '{prop}' property (has {', '.join(names)})")
    face_names = found["face"].dtype.names or ()
    index_name = next((n for n in _FACE_INDEX_NAMES if n in face_names), None)
    if index_name is None:
        raise SceneFileError(f"{path}: face element: no 'vertex_indices' list property")
    vertex = found["vertex"]
    vertices = np.column_stack([vertex["x"], vertex["y"], vertex["z"]]).astype(np.float64)
    triangles = np.asarray(found["face"][index_name], dtype=np.int64).reshape(-1, 3)
    if triangles.size and (triangles.min() < 0 or triangles.max() >= len(vertices)):
        raise SceneFileError(f"{path}: face element: vertex_indices outside 0..{len(vertices) - 1}")
    if not np.isfinite(vertices).all():
        raise SceneFileError(f"{path}: vertex element: NaN or infinite coordinates")
    object_ids = np.asarray(found["face"]["object_id"], dtype=np.int64).astype(np.int32)
    return vertices, triangles.astype(np.int32), object_ids


def instance_ids_from_object_ids(object_ids: NDArray[np.int32], house: House, path: Path) -> NDArray[np.int32]:
    """(M,) instance ids of faces with MP3D object ids (-1: none -> 0); an id that is no object of
    the house is a `SceneFileError`."""
    ids = np.where(object_ids >= 0, object_ids + INSTANCE_ID_OFFSET, 0).astype(np.int32)
    unknown = np.setdiff1d(np.unique(object_ids[object_ids >= 0]), np.fromiter(house.objects, np.int64))
    if unknown.size:
        face = int(np.flatnonzero(object_ids == unknown[0])[0])
        raise SceneFileError(f"{path}: face {face}: object_id {int(unknown[0])} is not an object of "
                             f"{house.path.name} ({len(house.objects)} objects)")
    return ids


# ---------------------------------------------------------------- the scene's semantics


def mp3d_semantics(house_path: Path, semantic_ply: Path | None, vertices_world: NDArray[np.float64],
                   triangles: NDArray[np.int32]) -> dict[str, Any]:
    """Scene keyword arguments (instances, rooms, floors, doors, per-triangle ids, metadata) from an MP3D
    `.house` and, when given, its `_semantic.ply` (module docstring; both z up, world frame)."""
    house = read_house(house_path)
    floors, level_floor = house_floors(house)
    metadata: dict[str, Any] = {"semantics": "mp3d", "house": house_path.name,
                                "instance_id": f"MP3D object index + {INSTANCE_ID_OFFSET}"}
    ids = np.zeros(len(triangles), dtype=np.int32)
    if semantic_ply is not None:
        sem_vertices, sem_triangles, object_ids = read_semantic_ply(semantic_ply)
        sem_ids = instance_ids_from_object_ids(object_ids, house, semantic_ply)
        ids = transfer_triangle_ids(vertices_world, triangles, sem_vertices, sem_triangles, sem_ids)
        metadata["semantic_mesh"] = semantic_ply.name
    instances = house_instances(house, level_floor, floors)
    rooms = house_rooms(house, level_floor, floors)
    doors = house_doors(house.portals.values(), rooms, house_path)
    labelled = float(np.mean(ids > 0)) if len(ids) else 0.0
    log.info("%s: %d floors, %d rooms, %d doors, %d objects; per-triangle ids %s", house_path, len(floors),
             len(rooms), len(doors), len(instances), f"from {semantic_ply.name} ({100.0 * labelled:.0f}% labelled)" if semantic_ply
             else "unknown (no _semantic.ply: all 0)")
    return {"triangle_instance_ids": ids, "instances": instances, "rooms": rooms, "floors": floors,
            "doors": doors, "metadata": metadata}
