"""Repairs what real lanelet2 maps contain before lanelet2 reads them, for `xfer import interaction`.

`repair(path)` reads the OSM XML itself (ElementTree, never lanelet2) and returns
a `Repaired`: the text lanelet2 should read instead (or None when nothing needed
changing), one line per repair, warnings about parts left out, and the problems
that cannot be repaired (the caller refuses the map with them).

What real maps hold, and what is done with it:

* **A lanelet border split into several ways.** The INTERACTION maps were drawn
  in JOSM, which leaves a line string as several ways, so a lanelet relation can
  have two to four `left` or `right` members. lanelet2's loader then reports
  "Lanelet has not exactly one right border!" and keeps a lanelet whose border is
  not a line, and its routing graph crashes its process on it. Ways that chain
  end to end (a way's first or last node is the next one's first or last node,
  whatever orientation each is drawn in) are joined into one new way over the
  same nodes. Lanelets bordered by the same parts share the one joined way, as
  adjacent lanelets share their border. lanelet2's loader orients every border
  by its role afterwards, so the orientation of the join does not matter. The
  joined way takes the tags of its first part; where the parts' `type` or
  `subtype` differ, each part's is kept in the tag `xfer:parts` and said in the
  repair line.
* **Border ways that do not chain**, a border member that names a way not in the
  file, and a lanelet with no left or no right border: problems, named by the
  lanelet and way ids. They are never passed to lanelet2.
* **Areas (`multipolygon` relations) whose outer members do not form exactly one
  closed ring.** lanelet2 says "Areas must have exactly one outer ring!". xfer
  uses no areas (freespace, parking, keep-out), so such an area is left out of
  the text lanelet2 reads, with a warning naming it, rather than refusing the map.
"""
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field


@dataclass
class Repaired:
    text: str | None = None
    repairs: list = field(default_factory=list)
    warnings: list = field(default_factory=list)
    problems: list = field(default_factory=list)
    # primitive id -> what it is ("lanelet", "area", "regulatory element", "way", "node", ...)
    kinds: dict = field(default_factory=dict)


def _tags(elem):
    return {t.get("k"): t.get("v") for t in elem.findall("tag")}


def _chain(parts):
    """The node list of `parts` [(way id, [node ids])] joined end to end, or None and why not."""
    pending = list(parts)
    first_id, nodes = pending.pop(0)
    nodes = list(nodes)
    while pending:
        for i, (wid, ns) in enumerate(pending):
            if ns[0] == nodes[-1]:
                nodes += ns[1:]
            elif ns[-1] == nodes[-1]:
                nodes += ns[::-1][1:]
            elif ns[-1] == nodes[0]:
                nodes = ns[:-1] + nodes
            elif ns[0] == nodes[0]:
                nodes = ns[::-1][:-1] + nodes
            else:
                continue
            pending.pop(i)
            break
        else:
            loose = ", ".join(str(w) for w, _ in pending)
            return None, f"way(s) {loose} share no end node with the rest"
    if len(set(nodes)) != len(nodes):
        return None, "together they run over a node twice (a loop, not one line)"
    return nodes, None


def _ring_count(ways):
    """How many closed rings the ways [[node ids]] form end to end, or None if they leave a loose end."""
    pending = [list(w) for w in ways if len(w) >= 2]
    rings = 0
    while pending:
        ring = pending.pop(0)
        while ring[0] != ring[-1]:
            for i, ns in enumerate(pending):
                if ns[0] == ring[-1]:
                    ring += ns[1:]
                elif ns[-1] == ring[-1]:
                    ring += ns[::-1][1:]
                else:
                    continue
                pending.pop(i)
                break
            else:
                return None
        rings += 1
    return rings


def repair(path):
    """What lanelet2 should read instead of the map at `path` (see the module docstring)."""
    out = Repaired()
    tree = ET.parse(path)
    root = tree.getroot()
    ways, relations, ids = {}, [], []
    for elem in root:
        i = elem.get("id")
        if i is None:
            continue
        try:
            ids.append(abs(int(i)))
        except ValueError:
            continue
        if elem.tag == "node":
            out.kinds[int(i)] = "node"
        elif elem.tag == "way":
            ways[int(i)] = elem
            out.kinds[int(i)] = "way"
        elif elem.tag == "relation":
            relations.append(elem)
    next_id = max(ids, default=0) + 1
    nodes_of = {wid: [int(n.get("ref")) for n in w.findall("nd")] for wid, w in ways.items()}
    last_way = next((e for e in reversed(root) if e.tag == "way"), None)
    changed = False
    joined = {}  # sorted part ids -> new way id
    dropped = set()

    for rel in relations:
        rid = int(rel.get("id"))
        tags = _tags(rel)
        kind = tags.get("type")
        if kind == "lanelet":
            out.kinds[rid] = "lanelet"
            for role in ("left", "right"):
                members = [m for m in rel.findall("member") if m.get("role") == role and m.get("type") == "way"]
                if not members:
                    out.problems.append(f"lanelet {rid} has no {role} border (no way with the role `{role}`)")
                    continue
                part_ids = [int(m.get("ref")) for m in members]
                missing = [w for w in part_ids if w not in ways]
                if missing:
                    out.problems.append(f"lanelet {rid}'s {role} border names way(s) {', '.join(map(str, missing))}, which are not in the map")
                    continue
                if len(members) == 1:
                    continue
                short = [w for w in part_ids if len(nodes_of[w]) < 2]
                if short:
                    out.problems.append(f"lanelet {rid}'s {role} border: way(s) {', '.join(map(str, short))} have fewer than two nodes")
                    continue
                nodes, why = _chain([(w, nodes_of[w]) for w in part_ids])
                if nodes is None:
                    out.problems.append(
                        f"lanelet {rid}'s {role} border is {len(part_ids)} ways ({', '.join(map(str, part_ids))}) that do not chain end to end: {why}"
                    )
                    continue
                key = tuple(sorted(part_ids))
                if key not in joined:
                    new = ET.Element("way", {"id": str(next_id), "visible": "true", "version": "1"})
                    # after the map's last way: every reader finds ways before relations
                    root.insert(list(root).index(last_way) + 1 if last_way is not None else len(root), new)
                    last_way = new
                    for n in nodes:
                        ET.SubElement(new, "nd", {"ref": str(n)})
                    first_tags = _tags(ways[part_ids[0]])
                    kinds = [(_tags(ways[w]).get("type"), _tags(ways[w]).get("subtype")) for w in part_ids]
                    for k, v in first_tags.items():
                        ET.SubElement(new, "tag", {"k": k, "v": v})
                    if len(set(kinds)) > 1:
                        ET.SubElement(new, "tag", {"k": "xfer:parts", "v": ";".join(f"{w}={t or ''}/{s or ''}" for w, (t, s) in zip(part_ids, kinds))})
                    joined[key] = (next_id, len(set(kinds)) > 1, kinds)
                    ways[next_id] = new
                    nodes_of[next_id] = nodes
                    out.kinds[next_id] = "way"
                    next_id += 1
                new_id, mixed, kinds = joined[key]
                for m in members[1:]:
                    rel.remove(m)
                members[0].set("ref", str(new_id))
                changed = True
                note = f"repaired: lanelet {rid}'s {role} border from {len(part_ids)} ways ({', '.join(map(str, part_ids))}, joined as way {new_id})"
                if mixed:
                    note += "; the parts' types differ (" + ", ".join(f"{t or '?'}/{s or '?'}" for t, s in kinds) + "), kept in its tag xfer:parts"
                out.repairs.append(note)
        elif kind == "multipolygon":
            out.kinds[rid] = "area"
            outer = [nodes_of.get(int(m.get("ref")), []) for m in rel.findall("member") if m.get("role") == "outer" and m.get("type") == "way"]
            rings = _ring_count(outer)
            if rings != 1:
                what = f"{rings} outer rings" if rings is not None else "outer ways that do not close into a ring"
                out.warnings.append(
                    f"area {rid} ({tags.get('subtype', 'no subtype')}) has {what}, which lanelet2 cannot read: left out (xfer does not use areas)"
                )
                root.remove(rel)
                dropped.add(rid)
                changed = True
        elif kind == "regulatory_element":
            out.kinds[rid] = "regulatory element"
        else:
            out.kinds[rid] = f"relation of type {kind}"
    if dropped:
        for rel in root.findall("relation"):
            for m in list(rel.findall("member")):
                if m.get("type") == "relation" and int(m.get("ref")) in dropped:
                    rel.remove(m)
    if changed:
        out.text = ET.tostring(root, encoding="unicode")
    return out
