"""Reads an INTERACTION-dataset lanelet2 map (.osm) for `xfer import interaction`.

`load(path)` returns a JSON string (the Rust side runs this module through
embedded CPython and parses the string). Nothing here writes files or prints.

lanelet2 does everything lanelet2 does; this module only checks the input,
asks lanelet2 and copies the answers into plain data. The calls it uses:

* `lanelet2.projection.UtmProjector(lanelet2.io.Origin(0.0, 0.0))` and
  `lanelet2.io.loadRobust(path, projector)`: the map in the frame of the
  INTERACTION tracks (x east, y north, metres), and the loader's error
  messages (`lanelet2.io.load` would raise them instead). The loader sets
  every lanelet's direction from its left/right roles: it flips boundary ways
  drawn against the driving direction (`geometry::align`), so `leftBound`,
  `rightBound` and `centerline` of a loaded lanelet all run in its driving
  direction, whatever order the ways were drawn in. Lanelets of a loaded map
  are never `inverted()` (OSM has no such flag; lanelet2's writer writes an
  inverted lanelet with the roles of its driving direction); their boundary
  linestrings may be inverted views, which iterating them takes care of.
* `lanelet.centerline` (lanelet2's own, or the map's "centerline" member),
  `lanelet.leftBound` / `rightBound`, `lanelet.attributes`.
* `lanelet2.traffic_rules.create(Locations.Germany, Participants.Vehicle)`:
  `canPass(ll)`, `isOneWay(ll)`, `speedLimit(ll)`. Its `speedLimit` property
  is in km/h (so is `speedLimitKmH`; `speedLimitMPS` is m/s). It comes from a
  SpeedLimit regulatory element if the lanelet has one, else from a
  "speed_limit" attribute (a bare number is km/h; "mps", "m/s", "mph", "km/h"
  suffixes are understood), else from the rules' default for the lanelet's
  location/subtype (urban road 50 km/h, nonurban 100 km/h, no location means
  urban).
* `lanelet2.routing.RoutingGraph(map, rules)`: `following(ll)` (successors
  without lane changes) and `conflicting(ll)` (lanelets or areas whose area
  overlaps this one; lanelets only are kept). Inside a junction that is every
  junction lanelet whose polygon overlaps: the crossing ones, the ones that
  merge into the same exit and also the ones that diverge from the same
  approach (they overlap near their common start). Lanelets before and after
  a junction, which only touch their neighbours, have none. Lanelets that
  `canPass` refuses (walkways, crosswalks for a vehicle) are not in the
  graph: both lists are empty for them.
* Regulatory elements, from the map's regulatory element layer (so an element
  counts even where a lanelet does not reference it back) and from each
  lanelet's `regulatoryElements`:
  `RightOfWay.yieldLanelets()`, `.rightOfWayLanelets()`, `.stopLine` (the
  element's one "ref_line", or None); `AllWayStop.lanelets()` (its "yield"
  members, every one of which stops) and `.stopLines()` (its "ref_line"s, in
  the order of `lanelets()`; lanelet2 pairs them by position, all or none of
  the lanelets having one); `TrafficSign.refLines()` (kept when the line is a
  stop_line).
* `lanelet2.geometry.to2D`, `intersects2d`, `distance`, `toArcCoordinates`,
  `length2d`: which stop_line linestrings cross a lanelet near its end.

Output (all coordinates [x, y] in metres, in that frame):

    {"lanelets": [{
        "id": int,
        "centerline": [[x, y], ...],   driving direction
        "left": [[x, y], ...],         left boundary, driving direction
        "right": [[x, y], ...],        right boundary, driving direction
        "following": [id, ...],        routing graph successors
        "conflicting": [id, ...],      routing graph conflicting lanelets
        "speed_limit_mps": float|null, lanelet2's speedLimit, m/s
        "speed_limit_source": "regulatory_element"|"attribute"|"default"|null,
        "turn_direction": str|null,    the "turn_direction" attribute
        "subtype": str|null,           the "subtype" attribute
        "stop_lines": [[[x, y], ...], ...],  each as drawn in the map
        "yield": bool,
        "all_way_stop": bool,
        "right_of_way": [id, ...],     lanelets this one yields to
        "passable": bool,              rules.canPass: a vehicle may drive it
        "one_way": bool,               rules.isOneWay
        "attributes": {str: str}       all the lanelet's tags
     }, ...],                          sorted by id
     "bounds": {"x": [min, max], "y": [min, max]},  over all points of the map
     "errors": [str, ...],             lanelet2's loader messages that were not refused (none)
     "repairs": [str, ...],            what `osm_repair` changed before lanelet2 read the map
     "warnings": [str, ...]}           remarks: parts left out, loader messages about areas, a map far from the origin

Before lanelet2 reads the map, `xfer_osm_repair.repair` (osm_repair.py) joins
lanelet borders split into several ways and leaves out areas lanelet2 cannot
read; what it cannot repair is refused. After the loader, its messages are
looked at before anything is built on the map: a message about an area (xfer
uses none) is a warning, any other refuses the map with the primitive's id and
kind. Only then is the routing graph built. `load(path, progress)` calls
`progress(stage, messages)` before each step, so that the process running it
(`xfer lanelet2-read`, a child of `xfer import`) can say what lanelet2 was
doing if it crashes.
"""
import json
import math
import os
import re
import sys
import tempfile
import xml.etree.ElementTree as ET

import lanelet2
import lanelet2.geometry as geo
from lanelet2.core import AllWayStop, BasicPoint2d, ConstLanelet, RightOfWay, SpeedLimit, TrafficSign
from lanelet2.traffic_rules import Locations, Participants

try:
    import xfer_osm_repair  # as `xfer lanelet2-read` registers osm_repair.py
except ImportError:  # run by hand beside osm_repair.py
    import osm_repair as xfer_osm_repair

MAX_BYTES = 50 * 1024 * 1024
# Projected coordinates beyond this are not a map in the INTERACTION frame.
MAX_COORD = 1e7
# A map whose nearest point is farther than this from the origin is not centred
# like the INTERACTION maps (lat/lon near 0): a warning, not an error.
FAR_FROM_ORIGIN = 1e5
# A stop_line linestring belongs to a lanelet when it crosses the centreline
# (or passes this close to its end point) in the last STOP_NEAR_END metres and
# the second half of the lanelet.
STOP_TOUCH = 0.3
STOP_NEAR_END = 10.0


def _xy(points):
    return [[float(p.x), float(p.y)] for p in points]


def _prescan(path):
    """Checks that the file is OSM XML with lanelets and with lat/lon on every node."""
    missing, bad, lanelets = [], [], 0
    try:
        events = ET.iterparse(path, events=("start", "end"))
        _, root = next(events)
        if root.tag != "osm":
            raise ValueError(f"{path}: not an OSM XML file (its root element is <{root.tag}>, not <osm>); give an INTERACTION-dataset lanelet2 map (.osm)")
        depth = 1
        for event, elem in events:
            if event == "start":
                depth += 1
                continue
            depth -= 1
            if elem.tag == "node" and depth == 1:
                lat, lon = elem.get("lat"), elem.get("lon")
                if lat is None or lon is None:
                    missing.append(elem.get("id"))
                else:
                    try:
                        ok = abs(float(lat)) <= 90.0 and abs(float(lon)) <= 180.0
                    except ValueError:
                        ok = False
                    if not ok:
                        bad.append(elem.get("id"))
            elif elem.tag == "relation" and depth == 1:
                if any(t.get("k") == "type" and t.get("v") == "lanelet" for t in elem.iter("tag")):
                    lanelets += 1
            if depth == 1:
                elem.clear()
                root.clear()
    except ET.ParseError as e:
        raise ValueError(f"{path}: not an OSM XML file ({e}); give an INTERACTION-dataset lanelet2 map (.osm)") from None
    except StopIteration:
        raise ValueError(f"{path}: empty file; give an INTERACTION-dataset lanelet2 map (.osm)") from None
    if missing or bad:
        ids = ", ".join(str(i) for i in (missing + bad)[:5])
        raise ValueError(
            f"{path}: {len(missing)} node(s) without lat/lon and {len(bad)} with a lat/lon that is not a number in "
            f"[-90, 90] / [-180, 180] (e.g. id {ids}); lanelet2 would put the first at lat/lon 0 and drop the others. "
            "Give every node its WGS84 lat and lon (INTERACTION's maps have them; a map with only local_x/local_y "
            "tags must be converted first)"
        )
    if lanelets == 0:
        raise ValueError(f"{path}: not a lanelet2 map: no relation of type=lanelet")


def _messages(errors):
    """lanelet2's loader messages, one per problem (without its heading line)."""
    out = []
    for e in errors:
        e = str(e)
        if e.startswith("Errors ocurred while parsing"):
            continue
        out.append(e.strip().removeprefix("- "))
    return out


def _attr(ll, key):
    attrs = ll.attributes
    return str(attrs[key]) if key in attrs else None


def _speed(rules, ll):
    try:
        info = rules.speedLimit(ll)
    except Exception:  # lanelet2 cannot interpret the map's speed limit sign
        return None, None
    mps = float(info.speedLimit) / 3.6  # the property is in km/h
    if not math.isfinite(mps) or mps <= 0:
        return None, None
    if len(ll.speedLimits()) > 0:
        source = "regulatory_element"
    elif any(str(k).startswith("speed_limit") for k in ll.attributes.keys()):
        source = "attribute"
    else:
        source = "default"
    return round(mps, 9), source


def _stop_line_near_end(centerline2d, length, stop):
    """Whether the stop line crosses the centreline in its last part (or touches its end)."""
    s2d = geo.to2D(stop)
    if len(s2d) < 2:
        return False
    end = centerline2d[len(centerline2d) - 1]
    end = BasicPoint2d(end.x, end.y)
    touches_end = geo.distance(s2d, end) <= STOP_TOUCH
    if not touches_end and not geo.intersects2d(centerline2d, s2d):
        return False
    if touches_end:
        return True
    mid = BasicPoint2d((s2d[0].x + s2d[len(s2d) - 1].x) / 2, (s2d[0].y + s2d[len(s2d) - 1].y) / 2)
    s = geo.toArcCoordinates(centerline2d, mid).length
    return s >= length / 2 and length - s <= STOP_NEAR_END


def _load_map(path, text=None):
    """lanelet2's map and loader messages, of `path` or else of the repaired `text`."""
    projector = lanelet2.projection.UtmProjector(lanelet2.io.Origin(0.0, 0.0))
    if text is None and path.endswith(".osm"):
        return lanelet2.io.loadRobust(path, projector)
    # lanelet2 picks its parser by the file name's extension
    with tempfile.TemporaryDirectory() as tmp:
        name = os.path.join(tmp, "map.osm")
        if text is None:
            os.symlink(os.path.abspath(path), name)
        else:
            with open(name, "w", encoding="utf-8") as f:
                f.write(text)
        return lanelet2.io.loadRobust(name, projector)


PRIMITIVE = re.compile(r"primitive (-?\d+)")


def _judge(path, messages, kinds):
    """lanelet2's loader messages split into warnings (about areas) and refusals (the rest), each named."""
    warnings, refused = [], []
    for m in messages:
        found = PRIMITIVE.search(m)
        kind = kinds.get(int(found.group(1))) if found else None
        if kind == "area":
            warnings.append(f"lanelet2 could not read area {found.group(1)} ({m}): ignored, xfer does not use areas")
        elif kind is not None:
            refused.append(f"{kind} {found.group(1)}: {m}")
        else:
            refused.append(m)
    if refused:
        raise ValueError(
            f"{path}: lanelet2 reported {len(refused)} problem(s) loading it that xfer cannot repair, "
            "so its geometry cannot be trusted:\n  - " + "\n  - ".join(refused[:12])
            + (f"\n  - ... and {len(refused) - 12} more" if len(refused) > 12 else "")
            + "\n  (hint: a broken or hand-edited map; re-download it, or fix these primitives in JOSM)"
        )
    return warnings


def _silent(stage, messages):
    pass


def stderr_progress(stage, messages):
    """Progress for `xfer lanelet2-read`: one line a stage and a message, read by its parent."""
    for m in messages:
        sys.stderr.write("xfer-lanelet2 message: " + m.replace("\n", " ") + "\n")
    sys.stderr.write("xfer-lanelet2 stage: " + stage + "\n")
    sys.stderr.flush()


def load(path: str, progress=_silent, checked=True) -> str:
    """The map at `path` as a JSON string (see the module docstring). With
    `checked` false (`xfer import --unchecked`, to diagnose a map) nothing is
    repaired and the loader's messages are warnings: lanelet2 reads the map as
    it is, and may crash on it."""
    path = os.fspath(path)
    if not os.path.exists(path):
        raise ValueError(f"{path}: no such file; give the path of an INTERACTION-dataset lanelet2 map (maps/*.osm)")
    if not os.path.isfile(path):
        raise ValueError(f"{path}: not a file; give the path of an INTERACTION-dataset lanelet2 map (maps/*.osm)")
    size = os.path.getsize(path)
    if size > MAX_BYTES:
        raise ValueError(
            f"{path}: {size / 1e6:.0f} MB, more than {MAX_BYTES // (1024 * 1024)} MB: this does not look like an intersection map "
            "(INTERACTION's maps are well under 1 MB); give the map of one intersection"
        )
    progress("reading the OSM XML", [])
    _prescan(path)
    progress("repairing split lanelet borders and unreadable areas", [])
    fixed = xfer_osm_repair.repair(path) if checked else xfer_osm_repair.Repaired()
    if fixed.problems:
        raise ValueError(
            f"{path}: {len(fixed.problems)} problem(s) that xfer cannot repair, so lanelet2 would misread the map:\n  - "
            + "\n  - ".join(fixed.problems[:12])
            + (f"\n  - ... and {len(fixed.problems) - 12} more" if len(fixed.problems) > 12 else "")
            + "\n  (hint: every lanelet needs one left and one right border; ways of one border must meet end to end: join or fix them in JOSM)"
        )
    progress("loading the map with lanelet2.io.loadRobust", fixed.repairs + fixed.warnings)
    try:
        lmap, errors = _load_map(path, fixed.text)
    except RuntimeError as e:
        raise ValueError(f"{path}: lanelet2 cannot read it: {e}") from None
    messages = _messages(errors)
    progress("checking the loader's messages", messages)
    if checked:
        area_warnings = _judge(path, messages, fixed.kinds)
    else:
        area_warnings = [f"unchecked: lanelet2 said: {m}" for m in messages]

    lanelets = sorted(lmap.laneletLayer, key=lambda ll: ll.id)
    if not lanelets:
        raise ValueError(f"{path}: not a lanelet2 map: no relation of type=lanelet could be loaded ({len(errors)} loader message(s): {' '.join(errors)[:500]})")

    xs, ys = [], []
    for p in lmap.pointLayer:
        xs.append(float(p.x))
        ys.append(float(p.y))
    if not xs or not all(math.isfinite(v) and abs(v) <= MAX_COORD for v in xs + ys):
        raise ValueError(
            f"{path}: its points project to absurd coordinates (beyond {MAX_COORD:.0e} m from lat/lon 0, or not finite); "
            "the map needs WGS84 lat/lon on every node, as INTERACTION's maps have (projected with UTM, origin lat/lon 0)"
        )
    warnings = fixed.warnings + area_warnings
    nearest = min(math.hypot(x, y) for x, y in zip(xs, ys))
    if nearest > FAR_FROM_ORIGIN:
        warnings.append(
            f"the map's nearest point is {nearest / 1000:.0f} km from the origin of the INTERACTION frame (lat/lon 0); "
            "INTERACTION's maps lie around it, so this map's tracks would not line up"
        )

    rules = lanelet2.traffic_rules.create(Locations.Germany, Participants.Vehicle)
    progress("building the routing graph (lanelet2.routing.RoutingGraph)", [])
    graph = lanelet2.routing.RoutingGraph(lmap, rules)
    progress("reading the regulatory elements, the successors and the conflicts", [])

    ids = {ll.id for ll in lanelets}
    yields, aws, row = set(), set(), {}
    stops = {}  # lanelet id -> {linestring id: linestring}

    def add_stop(lid, ls):
        if ls is not None and lid in ids:
            stops.setdefault(lid, {})[ls.id] = ls

    def regulate(elem):
        if isinstance(elem, RightOfWay):
            others = [l.id for l in elem.rightOfWayLanelets()]
            for y in elem.yieldLanelets():
                yields.add(y.id)
                row.setdefault(y.id, [])
                row[y.id].extend(i for i in others if i not in row[y.id] and i != y.id)
                add_stop(y.id, elem.stopLine)
        elif isinstance(elem, AllWayStop):
            members = list(elem.lanelets())
            lines = list(elem.stopLines())
            for i, ll in enumerate(members):
                yields.add(ll.id)
                aws.add(ll.id)
                if len(lines) == len(members):
                    add_stop(ll.id, lines[i])
        elif isinstance(elem, TrafficSign) and not isinstance(elem, SpeedLimit):
            for lid in elem_lanelets.get(elem.id, ()):
                for ref in elem.refLines():
                    if _attr(ref, "type") == "stop_line":
                        add_stop(lid, ref)

    # which lanelets reference which element (TrafficSign has no lanelet role of its own)
    elem_lanelets = {}
    for ll in lanelets:
        for elem in ll.regulatoryElements:
            elem_lanelets.setdefault(elem.id, []).append(ll.id)
    seen = set()
    for elem in list(lmap.regulatoryElementLayer) + [e for ll in lanelets for e in ll.regulatoryElements]:
        if elem.id not in seen:
            seen.add(elem.id)
            regulate(elem)

    stop_candidates = [ls for ls in lmap.lineStringLayer if "type" in ls.attributes and ls.attributes["type"] == "stop_line"]

    out = []
    for ll in lanelets:
        center = ll.centerline
        c2d = geo.to2D(center)
        length = geo.length2d(ll)
        if len(c2d) >= 2:
            for ls in stop_candidates:
                if _stop_line_near_end(c2d, length, ls):
                    add_stop(ll.id, ls)
        passable = bool(rules.canPass(ll))
        following, conflicting = [], []
        if passable:
            for f in graph.following(ll):
                if f.id in ids and f.id not in following and not f.inverted():
                    following.append(f.id)
            for c in graph.conflicting(ll):
                if isinstance(c, ConstLanelet) and c.id in ids and c.id != ll.id and c.id not in conflicting:
                    conflicting.append(c.id)
        speed, source = _speed(rules, ll)
        out.append(
            {
                "id": int(ll.id),
                "centerline": _xy(center),
                "left": _xy(ll.leftBound),
                "right": _xy(ll.rightBound),
                "following": sorted(following),
                "conflicting": sorted(conflicting),
                "speed_limit_mps": speed,
                "speed_limit_source": source,
                "turn_direction": _attr(ll, "turn_direction"),
                "subtype": _attr(ll, "subtype"),
                "stop_lines": [_xy(ls) for _, ls in sorted(stops.get(ll.id, {}).items())],
                "yield": ll.id in yields,
                "all_way_stop": ll.id in aws,
                "right_of_way": sorted(row.get(ll.id, [])),
                "passable": passable,
                "one_way": bool(rules.isOneWay(ll)),
                "attributes": {str(k): str(v) for k, v in ll.attributes.items()},
            }
        )
    result = {
        "lanelets": out,
        "bounds": {"x": [min(xs), max(xs)], "y": [min(ys), max(ys)]},
        "errors": [],
        "repairs": fixed.repairs,
        "warnings": warnings,
    }
    return json.dumps(result, allow_nan=False)


if __name__ == "__main__":  # for trying it by hand: PYTHONPATH=. python lanelet2_map.py MAP.osm

    print(load(sys.argv[1], stderr_progress))
