//! A road map as a graph of lanes — what lanelet2 reads from an INTERACTION
//! map (`src/import/lanelet2_map.py`) — and the intersection file derived
//! from one of its controlled approaches: the stop-line pose, the ego's path
//! through the junction, the conflict zone, the lanes of crossing traffic,
//! the bounds and the turn speed. Pure geometry on plain data, so it is
//! tested without Python.
//!
//! The rules, documented in docs/recordings.md:
//! - an **approach** is a lanelet that yields (a `right_of_way` yield
//!   lanelet or an `all_way_stop` lanelet), stopping at its stop line, or
//!   where it enters the junction when it has none; on a map with no
//!   right-of-way or all-way-stop element at all (an uncontrolled junction),
//!   every lanelet that enters the junction is one, stopping where it enters
//!   (the approach is then "from geometry");
//! - a **manoeuvre** follows the routing graph from the approach through the
//!   lanelets that have conflicting lanelets (the junction) to the first one
//!   that has none (the exit); it is left, right or straight by the turn
//!   between the stop line and the exit;
//! - the **conflict zone** is the ego's own corridor (its lane's width about
//!   the path) from the stop line to the last point where the ego's body
//!   (its width about the path) overlaps a conflicting lanelet (lanelets
//!   that leave the same lanelet as one on the path are the ego's
//!   alternatives, not conflicts), cut back so that the ego is clear before
//!   the next stop line on its (extended) path, where a queue forms;
//! - the **path** runs on through following lanelets until the ego can clear
//!   the zone by its length plus the clear margin;
//! - the **crossing lanes** are each conflicting lanelet chained back through
//!   every branch of its predecessors (a tree walked back up to `LANE_BACK`
//!   m: each root-to-conflict path is one lane, so that two approaches that
//!   merge upstream are both seen) and on through each of its successors;
//!   a lane that lies wholly within another is dropped;
//! - the **mask** is the ego's own lane (its lane's width about the approach
//!   centreline) from `MASK_GAP` m before the stop line back through its
//!   predecessors, up to `LANE_BACK` m: recorded cars there queue with the ego
//!   and are left out of the replay (see `recording`, "Masks").
use std::collections::{BTreeMap, BTreeSet};

use serde::Deserialize;

use super::geometry::{closest, inside, length, point_at, project, Vec2};
use super::recording::{Bounds, IntersectionFile, Pose};
use super::{EGO_HALF_WIDTH, EGO_LENGTH};

/// How far back the crossing lanes reach from their conflict, m.
pub const LANE_BACK: f64 = 100.0;
/// The mask stops this far before the stop line, m, so that traffic
/// crossing just beyond the line is never masked.
pub const MASK_GAP: f64 = 0.5;
/// At most this many branches back from one conflicting lanelet become crossing lanes.
pub const MAX_BRANCHES: usize = 16;
/// How far on past the zone the path runs beyond what clearing needs, m.
pub const PATH_SLACK: f64 = 10.0;
/// Sampling step along the path, m.
const STEP: f64 = 0.25;
/// A turn sharper than this is left or right, degrees.
const TURN_DEG: f64 = 45.0;
/// A turn sharper than this is a U-turn, degrees.
const U_TURN_DEG: f64 = 135.0;

/// One lanelet, as `lanelet2_map.load` gives it (coordinates in metres, in
/// the tracks' frame; every line in the driving direction).
#[derive(Clone, Debug, Deserialize)]
pub struct Lane {
    pub id: i64,
    pub centerline: Vec<[f64; 2]>,
    pub left: Vec<[f64; 2]>,
    pub right: Vec<[f64; 2]>,
    #[serde(default)]
    pub following: Vec<i64>,
    #[serde(default)]
    pub conflicting: Vec<i64>,
    #[serde(default)]
    pub speed_limit_mps: Option<f64>,
    /// Where the limit came from: "regulatory_element", "attribute" or "default" (lanelet2's rules' default).
    #[serde(default)]
    pub speed_limit_source: Option<String>,
    #[serde(default)]
    pub stop_lines: Vec<Vec<[f64; 2]>>,
    #[serde(default, rename = "yield")]
    pub yields: bool,
    #[serde(default)]
    pub all_way_stop: bool,
}

/// A map: its lanelets, its extent, and what the loader complained of.
#[derive(Clone, Debug, Deserialize)]
pub struct LaneMap {
    pub lanelets: Vec<Lane>,
    pub bounds: Bounds,
    #[serde(default)]
    pub errors: Vec<String>,
    #[serde(default)]
    pub warnings: Vec<String>,
    /// What was repaired in the map before lanelet2 read it ("repaired: lanelet 30019's right border from 3 ways ...").
    #[serde(default)]
    pub repairs: Vec<String>,
}

/// Left, right, straight on, or back (a U-turn).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Turn {
    Left,
    Straight,
    Right,
    UTurn,
}

impl Turn {
    pub fn name(self) -> &'static str {
        match self {
            Turn::Left => "left",
            Turn::Straight => "straight",
            Turn::Right => "right",
            Turn::UTurn => "u-turn",
        }
    }
}

/// One manoeuvre from one controlled approach.
#[derive(Clone, Debug, PartialEq)]
pub struct Candidate {
    /// "<approach lanelet>-<turn>", with "-2", "-3" for further paths of the same turn.
    pub id: String,
    pub approach: i64,
    pub control: &'static str,
    pub turn: Turn,
    /// Turn angle, degrees, counter-clockwise positive.
    pub angle_deg: f64,
    /// The lanelets from the approach through the junction to the exit.
    pub lanelets: Vec<i64>,
}

/// What can go wrong deriving an intersection file.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum LaneMapError {
    #[error("the map has no stop- or yield-controlled approach: no lanelet yields (a right_of_way yield lanelet or an all_way_stop lanelet), and none enters a junction (no lanelet has a conflicting lanelet after it)\n  (hint: xfer imports unsignalised intersections: approaches with a right_of_way or all_way_stop regulatory element, or, on a map without any, lanelets that enter a junction)")]
    NoApproach,
    #[error("no manoeuvre `{given}` here; the map offers: {offered}\n  (hint: pass one of them with --approach)")]
    UnknownCandidate { given: String, offered: String },
    #[error("`{given}` is ambiguous: {matches}\n  (hint: pass the full id with --approach)")]
    Ambiguous { given: String, matches: String },
    #[error("the path of {id} ends {after:.1} m after its conflict zone, but the ego needs {needed:.1} m (its length {EGO_LENGTH} m plus the clear margin) to clear it, and the map has no lanelet after it\n  (hint: choose another manoeuvre, or a map that includes the exit road)")]
    PathTooShort { id: String, after: f64, needed: f64 },
    #[error("the path of {id} never overlaps a conflicting lanelet: there is nothing to wait for on this manoeuvre\n  (hint: choose another manoeuvre)")]
    NoConflict { id: String },
    #[error("on {id}, the next stop line lies {next_stop:.1} m along the path, so the ego ({needed:.1} m with its length and the clear margin) cannot be clear of the first crossing traffic ({first_clear:.1} m along) before that queue\n  (hint: choose another manoeuvre; xfer's fixed go profile cannot stop between the two)")]
    QueueTooClose {
        id: String,
        next_stop: f64,
        first_clear: f64,
        needed: f64,
    },
    #[error("lanelet {0} has fewer than two centreline points")]
    Degenerate(i64),
}

fn v(p: [f64; 2]) -> Vec2 {
    Vec2::new(p[0], p[1])
}

fn line(points: &[[f64; 2]]) -> Vec<Vec2> {
    points.iter().copied().map(v).collect()
}

/// Where segment a0–a1 crosses segment b0–b1, as the fraction along a.
fn crossing(a0: Vec2, a1: Vec2, b0: Vec2, b1: Vec2) -> Option<f64> {
    let (r, s) = (a1 - a0, b1 - b0);
    let den = r.x * s.y - r.y * s.x;
    if den.abs() < 1e-12 {
        return None;
    }
    let q = b0 - a0;
    let t = (q.x * s.y - q.y * s.x) / den;
    let u = (q.x * r.y - q.y * r.x) / den;
    ((0.0..=1.0).contains(&t) && (0.0..=1.0).contains(&u)).then_some(t)
}

/// Arc length along `path` where it first crosses `stop`, if it does.
fn crossing_at(path: &[Vec2], stop: &[Vec2]) -> Option<f64> {
    let mut s0 = 0.0;
    let mut best: Option<f64> = None;
    for w in path.windows(2) {
        let l = (w[1] - w[0]).norm();
        for b in stop.windows(2) {
            if let Some(t) = crossing(w[0], w[1], b[0], b[1]) {
                best = Some(best.map_or(s0 + t * l, |x: f64| x.min(s0 + t * l)));
            }
        }
        if best.is_some() {
            return best;
        }
        s0 += l;
    }
    best
}

/// The direction of `path` at arc length `s`.
fn direction_at(path: &[Vec2], s: f64) -> Vec2 {
    let (a, b) = (
        point_at(path, (s - 0.5).max(0.0)),
        point_at(path, (s + 0.5).min(length(path))),
    );
    let d = b - a;
    d.scale(1.0 / d.norm().max(1e-9))
}

/// The part of `path` from arc length `from` to `to`.
fn slice(path: &[Vec2], from: f64, to: f64) -> Vec<Vec2> {
    let mut out = vec![point_at(path, from)];
    let mut s = 0.0;
    for w in path.windows(2) {
        s += (w[1] - w[0]).norm();
        if s > from && s < to {
            push_line(&mut out, &[w[1]]);
        }
    }
    push_line(&mut out, &[point_at(path, to)]);
    out
}

fn push_line(out: &mut Vec<Vec2>, more: &[Vec2]) {
    for p in more {
        if out.last().is_none_or(|q| (*p - *q).norm() > 0.01) {
            out.push(*p);
        }
    }
}

fn signed_angle_deg(a: Vec2, b: Vec2) -> f64 {
    (a.x * b.y - a.y * b.x).atan2(a.dot(b)).to_degrees()
}

fn round(p: Vec2) -> [f64; 2] {
    [
        (p.x * 1000.0).round() / 1000.0,
        (p.y * 1000.0).round() / 1000.0,
    ]
}

impl LaneMap {
    fn lane(&self, id: i64) -> Option<&Lane> {
        self.lanelets.iter().find(|l| l.id == id)
    }

    fn predecessors(&self) -> BTreeMap<i64, Vec<i64>> {
        let mut out: BTreeMap<i64, Vec<i64>> = BTreeMap::new();
        for l in &self.lanelets {
            for f in &l.following {
                out.entry(*f).or_default().push(l.id);
            }
        }
        out
    }

    /// The polygon a lanelet covers.
    fn area(l: &Lane) -> Vec<Vec2> {
        let mut poly = line(&l.left);
        poly.extend(line(&l.right).into_iter().rev());
        poly
    }

    /// Whether the map has any right-of-way or all-way-stop element (a lanelet that yields).
    pub fn controlled(&self) -> bool {
        self.lanelets.iter().any(|l| l.yields || l.all_way_stop)
    }

    /// Where a lanelet enters the junction, as arc length: its end when a
    /// lanelet after it has conflicts and it has none, its start when it has
    /// conflicts itself.
    fn entry_at(&self, l: &Lane) -> Option<f64> {
        if !l.conflicting.is_empty() {
            return Some(0.0);
        }
        l.following
            .iter()
            .filter_map(|f| self.lane(*f))
            .any(|f| !f.conflicting.is_empty())
            .then(|| length(&line(&l.centerline)))
    }

    /// Where the ego stops on an approach lanelet (arc length) and how it is
    /// controlled, or None when the lanelet is no approach (see the module docs).
    fn stop_of(&self, l: &Lane, controlled: bool) -> Option<(f64, &'static str)> {
        if l.centerline.len() < 2 {
            return None;
        }
        if !controlled {
            // Lanelets inside the junction are no approach of an uncontrolled one.
            return l
                .conflicting
                .is_empty()
                .then(|| self.entry_at(l))
                .flatten()
                .map(|s| (s, "uncontrolled (from geometry)"));
        }
        if !(l.yields || l.all_way_stop) {
            return None;
        }
        let (lined, unlined) = if l.all_way_stop {
            ("all-way stop", "all-way stop, no stop line")
        } else {
            ("yield (right of way)", "yield, no stop line")
        };
        match Self::stop_at(l) {
            Some(s) => Some((s, lined)),
            None => self.entry_at(l).map(|s| (s, unlined)),
        }
    }

    /// Where the approach's stop line crosses its centreline, as arc length (the first crossing stop line).
    fn stop_at(l: &Lane) -> Option<f64> {
        let c = line(&l.centerline);
        if l.stop_lines.is_empty() {
            return None;
        }
        l.stop_lines
            .iter()
            .filter_map(|s| crossing_at(&c, &line(s)))
            .reduce(f64::min)
            .or_else(|| {
                // A stop line drawn short of the centreline: its point nearest the end of the lane.
                let first = l.stop_lines.first()?;
                let mid = point_at(&line(first), length(&line(first)) / 2.0);
                Some(closest(&c, mid).s)
            })
    }

    /// Every manoeuvre from every controlled approach, in a stable order.
    pub fn candidates(&self) -> Vec<Candidate> {
        let mut out = Vec::new();
        let controlled = self.controlled();
        for a in &self.lanelets {
            let Some((s_stop, control)) = self.stop_of(a, controlled) else {
                continue;
            };
            let c = line(&a.centerline);
            let heading = direction_at(&c, s_stop);
            let mut found: Vec<(Turn, f64, Vec<i64>)> = Vec::new();
            self.walk(vec![a.id], !a.conflicting.is_empty(), &mut |chain| {
                let exit = self.lane(*chain.last().expect("chain"));
                let Some(exit) = exit.filter(|e| e.centerline.len() >= 2) else {
                    return;
                };
                let e = line(&exit.centerline);
                let angle = signed_angle_deg(heading, direction_at(&e, length(&e).min(2.0)));
                let turn = if angle.abs() > U_TURN_DEG {
                    Turn::UTurn
                } else if angle > TURN_DEG {
                    Turn::Left
                } else if angle < -TURN_DEG {
                    Turn::Right
                } else {
                    Turn::Straight
                };
                found.push((turn, angle, chain.to_vec()));
            });
            found.sort_by(|x, y| x.0.cmp(&y.0).then(x.2.cmp(&y.2)));
            let mut seen: BTreeMap<Turn, usize> = BTreeMap::new();
            for (turn, angle, lanelets) in found {
                let n = seen.entry(turn).or_default();
                *n += 1;
                let id = if *n == 1 {
                    format!("{}-{}", a.id, turn.name())
                } else {
                    format!("{}-{}-{n}", a.id, turn.name())
                };
                out.push(Candidate {
                    id,
                    approach: a.id,
                    control,
                    turn,
                    angle_deg: angle,
                    lanelets,
                });
            }
        }
        out
    }

    /// Depth-first through the routing graph: `chain` so far, whether it has
    /// entered the junction; calls `found` with each chain that reaches an exit.
    fn walk(&self, chain: Vec<i64>, in_junction: bool, found: &mut impl FnMut(&[i64])) {
        if chain.len() > 8 {
            return;
        }
        let last = self
            .lane(*chain.last().expect("chain"))
            .expect("lanelets in the chain exist");
        for next in &last.following {
            if chain.contains(next) {
                continue;
            }
            let Some(n) = self.lane(*next) else { continue };
            let mut c = chain.clone();
            c.push(*next);
            if n.conflicting.is_empty() && in_junction {
                found(&c);
            } else {
                self.walk(c, in_junction || !n.conflicting.is_empty(), found);
            }
        }
    }

    /// Every chain of lanelets that ends at `id` and reaches back through
    /// its predecessors, one per branch, until `LANE_BACK` m lie behind `id`
    /// or a lanelet has no predecessor (at most `MAX_BRANCHES` of them, the
    /// branches of lower lanelet ids first).
    fn branches_back(&self, preds: &BTreeMap<i64, Vec<i64>>, id: i64) -> Vec<Vec<i64>> {
        let mut done = Vec::new();
        let mut todo = vec![(vec![id], 0.0)];
        while let Some((chain, back)) = todo.pop() {
            let before: Vec<i64> = preds
                .get(&chain[0])
                .into_iter()
                .flatten()
                .copied()
                .filter(|p| !chain.contains(p))
                .collect();
            if back >= LANE_BACK || chain.len() >= 12 || before.is_empty() {
                done.push(chain);
                if done.len() >= MAX_BRANCHES {
                    break;
                }
                continue;
            }
            // Reversed onto the stack, so that the lowest id is walked first.
            for p in before.into_iter().rev() {
                let len = self.lane(p).map_or(0.0, |l| length(&line(&l.centerline)));
                let mut c = vec![p];
                c.extend(&chain);
                todo.push((c, back + len));
            }
        }
        done
    }

    /// Picks a candidate by full id, or by a turn name when only one has it.
    pub fn choose(&self, given: &str) -> Result<Candidate, LaneMapError> {
        let all = self.candidates();
        if all.is_empty() {
            return Err(LaneMapError::NoApproach);
        }
        if let Some(c) = all.iter().find(|c| c.id == given) {
            return Ok(c.clone());
        }
        let by_turn: Vec<&Candidate> = all.iter().filter(|c| c.turn.name() == given).collect();
        match by_turn.as_slice() {
            [one] => Ok((*one).clone()),
            [] => Err(LaneMapError::UnknownCandidate {
                given: given.into(),
                offered: all
                    .iter()
                    .map(|c| c.id.clone())
                    .collect::<Vec<_>>()
                    .join(", "),
            }),
            many => Err(LaneMapError::Ambiguous {
                given: given.into(),
                matches: many
                    .iter()
                    .map(|c| c.id.clone())
                    .collect::<Vec<_>>()
                    .join(", "),
            }),
        }
    }

    /// The intersection file of `c` for the tracks at `tracks` (as the file
    /// will name them), with `extent` the tracks' own bounds if known.
    pub fn derive(
        &self,
        c: &Candidate,
        tracks: &[std::path::PathBuf],
        extent: Option<&Bounds>,
        clear_margin: f64,
        source: String,
    ) -> Result<Derived, LaneMapError> {
        let lanes: Vec<&Lane> = c
            .lanelets
            .iter()
            .map(|id| self.lane(*id).expect("candidate lanelets exist"))
            .collect();
        for l in &lanes {
            if l.centerline.len() < 2 {
                return Err(LaneMapError::Degenerate(l.id));
            }
        }
        let approach = lanes[0];
        let (s_stop, _) = self
            .stop_of(approach, self.controlled())
            .expect("candidates have a stop point");
        let ac = line(&approach.centerline);
        let mut path = slice(&ac, s_stop, length(&ac));
        for l in &lanes[1..] {
            push_line(&mut path, &line(&l.centerline));
        }
        let stop = path[0];
        // The heading at the stop line is the approach's, just before it.
        let heading = {
            let d = point_at(&ac, s_stop) - point_at(&ac, (s_stop - 1.0).max(0.0));
            if d.norm() > 1e-6 {
                d.scale(1.0 / d.norm())
            } else {
                direction_at(&path, 0.0)
            }
        };
        // The ego's half lane: half the approach's width at the stop line.
        let (dl, _, _) = project(&line(&approach.left), stop);
        let (dr, _, _) = project(&line(&approach.right), stop);
        let half = ((dl + dr) / 2.0).max(EGO_HALF_WIDTH);

        // Conflicting lanelets: of every path lanelet, less the path itself and the
        // ego's alternatives (lanelets that leave the same lanelet as one on the path).
        let on_path: BTreeSet<i64> = c.lanelets.iter().copied().collect();
        let preds = self.predecessors();
        let siblings: BTreeSet<i64> = c
            .lanelets
            .iter()
            .flat_map(|id| preds.get(id).into_iter().flatten())
            .filter_map(|p| self.lane(*p))
            .chain(std::iter::once(approach))
            .flat_map(|l| l.following.iter().copied())
            .collect();
        let conflicting: BTreeSet<i64> = lanes
            .iter()
            .flat_map(|l| l.conflicting.iter().copied())
            .filter(|id| !on_path.contains(id) && !siblings.contains(id))
            .collect();
        let areas: Vec<Vec<Vec2>> = conflicting
            .iter()
            .filter_map(|id| self.lane(*id))
            .map(Self::area)
            .collect();
        let total = length(&path);
        let overlaps = |s: f64| {
            let p = point_at(&path, s);
            let d = direction_at(&path, s);
            // The ego's own body (its half width either side), not its lane, is what meets other traffic.
            let n = Vec2::new(-d.y, d.x).scale(EGO_HALF_WIDTH);
            areas
                .iter()
                .any(|a| inside(a, p) || inside(a, p + n) || inside(a, p - n))
        };
        let mut s_last = None;
        // Where the ego's body leaves the first crossing it overlaps.
        let mut first_clear = None;
        let mut s = 0.0;
        while s <= total {
            if overlaps(s) {
                s_last = Some(s);
            } else if s_last.is_some() && first_clear.is_none() {
                first_clear = Some(s);
            }
            s += STEP;
        }
        let Some(mut s_end) = s_last else {
            return Err(LaneMapError::NoConflict { id: c.id.clone() });
        };
        let mut notes = Vec::new();
        let needed = EGO_LENGTH + clear_margin;
        // Extend the path through following lanelets until the ego can clear the zone, plus some slack.
        let mut last = *lanes.last().expect("lanelets");
        let mut visited: BTreeSet<i64> = c.lanelets.iter().copied().collect();
        while length(&path) < s_end + needed + PATH_SLACK {
            match last
                .following
                .iter()
                .filter(|id| !visited.contains(id))
                .filter_map(|id| self.lane(*id))
                .find(|l| l.centerline.len() >= 2)
            {
                Some(next) => {
                    push_line(&mut path, &line(&next.centerline));
                    visited.insert(next.id);
                    last = next;
                }
                None => break,
            }
        }
        // Cut back before the next stop line on the (extended) path, so that "clear" is not inside its queue.
        let next_stop = self
            .lanelets
            .iter()
            .flat_map(|l| l.stop_lines.iter())
            .filter_map(|sl| crossing_at(&path, &line(sl)))
            .filter(|s| *s > 1.0)
            .reduce(f64::min);
        if let Some(ns) = next_stop {
            if s_end + needed > ns {
                let cut = (ns - needed).max(STEP);
                // Cut back into the first crossing, "clear" would leave the ego standing in traffic.
                let first = first_clear.unwrap_or(s_end);
                if cut < first {
                    return Err(LaneMapError::QueueTooClose {
                        id: c.id.clone(),
                        next_stop: ns,
                        first_clear: first,
                        needed,
                    });
                }
                notes.push(format!("the conflict zone is cut back from {s_end:.1} m to {cut:.1} m along the path, so that the ego is clear before the next stop line ({ns:.1} m on)"));
                s_end = cut.min(s_end);
            }
        }
        let after = length(&path) - s_end;
        if after < needed {
            return Err(LaneMapError::PathTooShort {
                id: c.id.clone(),
                after,
                needed,
            });
        }
        // The zone: the ego's corridor from the stop line to s_end.
        let zone = corridor(&path, 0.0, s_end, half);
        // The mask: the ego's lane behind the stop line, chained back through predecessors.
        let mut behind = slice(&ac, 0.0, s_stop);
        let mut first = approach.id;
        let mut seen = BTreeSet::from([first]);
        while length(&behind) < LANE_BACK + MASK_GAP && seen.len() < 12 {
            let Some(p) = preds
                .get(&first)
                .and_then(|v| v.iter().find(|p| !seen.contains(p)))
                .and_then(|p| self.lane(*p))
            else {
                break;
            };
            let mut back = line(&p.centerline);
            push_line(&mut back, &behind);
            behind = back;
            first = p.id;
            seen.insert(first);
        }
        let to = length(&behind) - MASK_GAP;
        let mask = if to > 1.0 {
            vec![corridor(&behind, (to - LANE_BACK).max(0.0), to, half)
                .into_iter()
                .map(round)
                .collect()]
        } else {
            Vec::new()
        };

        // Crossing lanes: each conflicting lanelet chained back through every
        // branch and on through each successor; a chain inside another is the same lane.
        let mut chains: Vec<Vec<i64>> = Vec::new();
        for id in &conflicting {
            let ahead: Vec<i64> = self
                .lane(*id)
                .map(|l| l.following.clone())
                .unwrap_or_default();
            for back in self.branches_back(&preds, *id) {
                let mut onward: Vec<Vec<i64>> = ahead
                    .iter()
                    .filter(|n| !back.contains(n))
                    .map(|n| {
                        let mut c = back.clone();
                        c.push(*n);
                        c
                    })
                    .collect();
                if onward.is_empty() {
                    onward.push(back.clone());
                }
                chains.extend(onward);
            }
        }
        let mut crossing_lanes = Vec::new();
        for (i, chain) in chains.iter().enumerate() {
            let within_another = chains.iter().enumerate().any(|(j, other)| {
                j != i
                    && other.len() >= chain.len()
                    && other.windows(chain.len()).any(|w| w == chain.as_slice())
                    && (other.len() > chain.len() || j < i)
            });
            if within_another {
                continue;
            }
            let mut pts = Vec::new();
            for l in chain.iter().filter_map(|i| self.lane(*i)) {
                push_line(&mut pts, &line(&l.centerline));
            }
            if pts.len() >= 2 {
                crossing_lanes.push(pts.iter().copied().map(round).collect::<Vec<_>>());
            }
        }

        // Bounds: the map's and the tracks', with a margin.
        let mut b = self.bounds.clone();
        if let Some(e) = extent {
            b.x = [b.x[0].min(e.x[0]), b.x[1].max(e.x[1])];
            b.y = [b.y[0].min(e.y[0]), b.y[1].max(e.y[1])];
        }
        let bounds = Bounds {
            x: [(b.x[0] - 5.0).floor(), (b.x[1] + 5.0).ceil()],
            y: [(b.y[0] - 5.0).floor(), (b.y[1] + 5.0).ceil()],
        };

        // The turn speed: the lowest speed limit the map states on the junction lanelets.
        let turn_speed = lanes[1..]
            .iter()
            .filter(|l| l.speed_limit_source.as_deref() != Some("default"))
            .filter_map(|l| l.speed_limit_mps)
            .filter(|v| *v > 0.0)
            .reduce(f64::min);
        if turn_speed.is_none() {
            notes.push("the map states no speed limit on the junction lanelets: turn_speed is left to xfer's default".into());
        }
        let psi = heading.y.atan2(heading.x);
        Ok(Derived {
            file: IntersectionFile {
                tracks: tracks.to_vec(),
                synthetic: false,
                source,
                stop_line: Pose {
                    x: round(stop)[0],
                    y: round(stop)[1],
                    psi_rad: (psi * 1e6).round() / 1e6,
                },
                ego_path: path.iter().copied().map(round).collect(),
                conflict_zone: zone.iter().copied().map(round).collect(),
                bounds,
                turn_speed: turn_speed.map(|v| (v * 100.0).round() / 100.0),
                lanes: crossing_lanes,
                labels: None,
                window: None,
                mask,
            },
            zone_end: s_end,
            conflicting: conflicting.into_iter().collect(),
            notes,
        })
    }

    /// The lanelet whose centreline lies nearest `p`.
    pub fn nearest(&self, p: Vec2) -> Option<i64> {
        self.lanelets
            .iter()
            .filter(|l| l.centerline.len() >= 2)
            .map(|l| (l.id, project(&line(&l.centerline), p).0))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(id, _)| id)
    }

    /// How far recorded positions sit from the nearest lane centreline: (median, 90th percentile), m.
    pub fn fit(&self, points: &[Vec2]) -> Option<(f64, f64)> {
        let lines: Vec<Vec<Vec2>> = self
            .lanelets
            .iter()
            .filter(|l| l.centerline.len() >= 2)
            .map(|l| line(&l.centerline))
            .collect();
        if lines.is_empty() || points.is_empty() {
            return None;
        }
        let mut d: Vec<f64> = points
            .iter()
            .map(|p| {
                lines
                    .iter()
                    .map(|l| project(l, *p).0)
                    .fold(f64::INFINITY, f64::min)
            })
            .collect();
        d.sort_by(f64::total_cmp);
        Some((d[d.len() / 2], d[(d.len() * 9 / 10).min(d.len() - 1)]))
    }
}

/// The polygon `half` either side of `path` from arc length `from` to `to`,
/// sampled every metre.
fn corridor(path: &[Vec2], from: f64, to: f64, half: f64) -> Vec<Vec2> {
    let mut left_side = Vec::new();
    let mut right_side = Vec::new();
    let mut s = from;
    loop {
        let p = point_at(path, s);
        let d = direction_at(path, s);
        let n = Vec2::new(-d.y, d.x).scale(half);
        left_side.push(p + n);
        right_side.push(p - n);
        if s >= to {
            break;
        }
        s = (s + 1.0).min(to);
    }
    left_side.extend(right_side.into_iter().rev());
    left_side
}

/// An intersection file derived from a map, with what the user should know.
#[derive(Clone, Debug)]
pub struct Derived {
    pub file: IntersectionFile,
    /// Arc length along the path where the zone ends, m.
    pub zone_end: f64,
    pub conflicting: Vec<i64>,
    pub notes: Vec<String>,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A straight lane from a to b, 3.2 m wide.
    fn lane(id: i64, a: [f64; 2], b: [f64; 2], following: &[i64], conflicting: &[i64]) -> Lane {
        let d = v(b) - v(a);
        let n = Vec2::new(-d.y, d.x).scale(1.6 / d.norm());
        let off = |p: [f64; 2], k: f64| [p[0] + k * n.x, p[1] + k * n.y];
        Lane {
            id,
            centerline: vec![a, b],
            left: vec![off(a, 1.0), off(b, 1.0)],
            right: vec![off(a, -1.0), off(b, -1.0)],
            following: following.to_vec(),
            conflicting: conflicting.to_vec(),
            speed_limit_mps: Some(8.0),
            speed_limit_source: Some("attribute".into()),
            stop_lines: Vec::new(),
            yields: false,
            all_way_stop: false,
        }
    }

    /// A 4-arm junction at the origin, box ±7.2 m: the ego from the south
    /// (1 → 2 straight, 1 → 3 left), eastbound 10 → 11 → 12 crossing both.
    fn junction() -> LaneMap {
        let mut approach = lane(1, [1.6, -50.0], [1.6, -7.2], &[2, 3], &[]);
        approach.stop_lines = vec![vec![[3.2, -7.2], [0.0, -7.2]]];
        approach.yields = true;
        LaneMap {
            lanelets: vec![
                approach,
                lane(2, [1.6, -7.2], [1.6, 7.2], &[4], &[3, 11]),
                lane(3, [1.6, -7.2], [-7.2, 1.6], &[5], &[2, 11]),
                lane(4, [1.6, 7.2], [1.6, 50.0], &[], &[]),
                lane(5, [-7.2, 1.6], [-50.0, 1.6], &[], &[]),
                lane(10, [-60.0, -1.6], [-7.2, -1.6], &[11], &[]),
                lane(11, [-7.2, -1.6], [7.2, -1.6], &[12], &[2, 3]),
                lane(12, [7.2, -1.6], [60.0, -1.6], &[], &[]),
            ],
            bounds: Bounds {
                x: [-60.0, 60.0],
                y: [-50.0, 50.0],
            },
            errors: Vec::new(),
            warnings: Vec::new(),
            repairs: Vec::new(),
        }
    }

    #[test]
    fn the_approach_and_its_manoeuvres_are_found() {
        let m = junction();
        let c = m.candidates();
        let ids: Vec<&str> = c.iter().map(|c| c.id.as_str()).collect();
        assert_eq!(ids, ["1-left", "1-straight"]);
        assert_eq!(c[0].lanelets, [1, 3, 5]);
        assert!((c[0].angle_deg - 90.0).abs() < 1.0, "{}", c[0].angle_deg);
        assert_eq!(m.choose("left").unwrap().id, "1-left");
        assert!(matches!(
            m.choose("right"),
            Err(LaneMapError::UnknownCandidate { .. })
        ));
    }

    #[test]
    fn the_derived_file_has_the_stop_line_the_path_and_a_zone_over_the_crossing() {
        let m = junction();
        let c = m.choose("1-straight").unwrap();
        let d = m
            .derive(&c, &["t.csv".into()], None, 1.0, String::new())
            .unwrap();
        let f = &d.file;
        assert_eq!((f.stop_line.x, f.stop_line.y), (1.6, -7.2));
        assert!((f.stop_line.psi_rad - std::f64::consts::FRAC_PI_2).abs() < 1e-6);
        assert_eq!(f.ego_path[0], [1.6, -7.2]);
        // The crossing lane covers y in [-3.2, 0]: the ego's centre leaves it 7.2 m past the stop line.
        assert!(
            (d.zone_end - 7.2).abs() < 0.3,
            "zone ends at {}",
            d.zone_end
        );
        assert_eq!(f.ego_path[1], [1.6, 7.2], "no repeated points");
        assert_eq!(
            d.conflicting,
            [11],
            "the approach's other successor is not a conflict"
        );
        assert_eq!(f.lanes.len(), 1);
        assert_eq!(f.lanes[0][0], [-60.0, -1.6]);
        assert_eq!(f.turn_speed, Some(8.0));
        // The path runs on far enough to clear the zone.
        assert!(length(&line(&f.ego_path)) >= d.zone_end + EGO_LENGTH + 1.0);
        let problems = f.check(std::path::Path::new("x.yaml"), &f.to_yaml());
        assert!(problems.is_empty(), "{problems:?}");
        // The mask: the ego's own lane, from just behind the stop line back.
        assert_eq!(f.mask.len(), 1);
        let mask = line(&f.mask[0]);
        assert!(inside(&mask, Vec2::new(1.6, -10.0)) && inside(&mask, Vec2::new(1.6, -45.0)));
        assert!(
            !inside(&mask, Vec2::new(1.6, -7.0)),
            "nothing past the stop line"
        );
        assert!(
            !inside(&mask, Vec2::new(-1.6, -10.0)),
            "nor the lane beside it"
        );
    }

    #[test]
    fn a_zone_that_would_end_in_the_next_queue_is_cut_back() {
        let mut m = junction();
        // A second road crossing at y = 20, and a stop line at y = 22, 29.2 m from the ego's: the
        // zone over both crossings is cut back, to past the first one.
        m.lanelets
            .push(lane(13, [7.2, 20.0], [-7.2, 20.0], &[], &[4]));
        m.lanelets[3].conflicting.push(13);
        m.lanelets[3].following.push(14);
        m.lanelets
            .push(lane(14, [1.6, 50.0], [1.6, 90.0], &[], &[]));
        m.bounds.y = [-50.0, 100.0];
        m.lanelets[3].stop_lines = vec![vec![[0.0, 22.0], [3.2, 22.0]]];
        let c = m.choose("1-straight").unwrap();
        let d = m
            .derive(&c, &["t.csv".into()], None, 1.0, String::new())
            .unwrap();
        assert!(
            d.zone_end + EGO_LENGTH + 1.0 <= 29.2 + 1e-9 && d.zone_end > 7.25,
            "{}",
            d.zone_end
        );
        assert!(d.notes.iter().any(|n| n.contains("cut back")));
    }

    #[test]
    fn a_next_stop_line_inside_the_first_crossing_is_refused() {
        let mut m = junction();
        // A stop line 2 m past the ego's: the ego cannot even clear the crossing lane (y up to 0) before it.
        m.lanelets[1].stop_lines = vec![vec![[0.0, -5.2], [3.2, -5.2]]];
        let c = m.choose("1-straight").unwrap();
        let e = m
            .derive(&c, &["t.csv".into()], None, 1.0, String::new())
            .unwrap_err();
        assert!(matches!(e, LaneMapError::QueueTooClose { .. }), "{e}");
    }

    #[test]
    fn a_path_without_room_to_clear_is_refused() {
        let mut m = junction();
        // The road ends 2 m past the crossing lane.
        m.lanelets[1] = lane(2, [1.6, -7.2], [1.6, 1.0], &[4], &[3, 11]);
        m.lanelets[3] = lane(4, [1.6, 1.0], [1.6, 2.0], &[], &[]);
        let c = m.choose("1-straight").unwrap();
        let e = m
            .derive(&c, &["t.csv".into()], None, 1.0, String::new())
            .unwrap_err();
        assert!(matches!(e, LaneMapError::PathTooShort { .. }), "{e}");
    }

    #[test]
    fn a_u_turn_is_its_own_manoeuvre() {
        let mut m = junction();
        // From the junction back south, beside the approach.
        m.lanelets[0].following.push(20);
        m.lanelets
            .push(lane(20, [1.6, -7.2], [-1.6, -7.2], &[21], &[11]));
        m.lanelets
            .push(lane(21, [-1.6, -7.2], [-1.6, -50.0], &[], &[]));
        let ids: Vec<String> = m.candidates().into_iter().map(|c| c.id).collect();
        assert_eq!(ids, ["1-left", "1-straight", "1-u-turn"]);
        assert!(matches!(
            m.choose("right"),
            Err(LaneMapError::UnknownCandidate { .. })
        ));
    }

    #[test]
    fn the_ego_s_alternatives_are_not_its_conflicts() {
        // The yield lanelet is the junction lanelet itself: its sibling shares the approach as predecessor.
        let mut m = junction();
        m.lanelets[0].yields = false;
        m.lanelets[0].stop_lines.clear();
        m.lanelets[1].yields = true;
        m.lanelets[1].stop_lines = vec![vec![[3.2, -7.0], [0.0, -7.0]]];
        let c = m.candidates();
        assert_eq!(
            c.iter().map(|c| c.id.as_str()).collect::<Vec<_>>(),
            ["2-straight"]
        );
        let d = m
            .derive(&c[0], &["t.csv".into()], None, 1.0, String::new())
            .unwrap();
        assert_eq!(
            d.conflicting,
            [11],
            "lanelet 3 leaves the same approach: an alternative, not a conflict"
        );
    }

    #[test]
    fn a_map_without_right_of_way_elements_has_its_approaches_from_geometry() {
        let mut m = junction();
        m.lanelets[0].yields = false;
        let c = m.candidates();
        let ids: Vec<&str> = c.iter().map(|c| c.id.as_str()).collect();
        // Every lanelet that enters the junction, none inside it.
        assert_eq!(ids, ["1-left", "1-straight", "10-straight"]);
        assert!(c
            .iter()
            .all(|c| c.control == "uncontrolled (from geometry)"));
        // The approach without a stop line stops where it enters: the end of lanelet 1.
        let d = m
            .derive(&c[1], &["t.csv".into()], None, 1.0, String::new())
            .unwrap();
        assert_eq!(d.file.ego_path[0], [1.6, -7.2]);
    }

    #[test]
    fn a_map_without_a_junction_has_no_approach() {
        let mut m = junction();
        m.lanelets[0].yields = false;
        for l in &mut m.lanelets {
            l.conflicting.clear();
        }
        assert!(m.candidates().is_empty());
        assert_eq!(m.choose("left").unwrap_err(), LaneMapError::NoApproach);
    }

    #[test]
    fn a_yield_lanelet_without_a_stop_line_stops_where_it_enters() {
        let mut m = junction();
        m.lanelets[0].stop_lines.clear();
        let c = m.candidates();
        assert_eq!(c.len(), 2);
        assert_eq!(c[0].control, "yield, no stop line");
    }

    /// The junction with the eastbound road split 30 m before the junction
    /// (10 → 13 → 11) and a second approach merging there (14, from the
    /// south-west), drawn with the lower id as EP0's lanelet 30015 has it.
    fn merge() -> LaneMap {
        let mut m = junction();
        m.lanelets[5] = lane(10, [-60.0, -1.6], [-37.2, -1.6], &[13], &[]);
        m.lanelets
            .push(lane(13, [-37.2, -1.6], [-7.2, -1.6], &[11], &[]));
        m.lanelets
            .push(lane(9, [-60.0, -25.0], [-37.2, -1.6], &[13], &[]));
        m.lanelets.sort_by_key(|l| l.id);
        m
    }

    #[test]
    fn every_branch_that_merges_upstream_is_a_crossing_lane() {
        let m = merge();
        let c = m.choose("1-straight").unwrap();
        let d = m
            .derive(&c, &["t.csv".into()], None, 1.0, String::new())
            .unwrap();
        let starts: Vec<[f64; 2]> = d.file.lanes.iter().map(|l| l[0]).collect();
        // Both the through lane from the west and the merging one, each timed separately.
        assert_eq!(
            starts,
            [[-60.0, -25.0], [-60.0, -1.6]],
            "{:?}",
            d.file.lanes
        );
        for l in &d.file.lanes {
            assert_eq!(
                *l.last().unwrap(),
                [60.0, -1.6],
                "each on to the exit: {l:?}"
            );
        }
    }

    #[test]
    fn a_crossing_lane_leaving_by_two_successors_is_two_lanes() {
        let mut m = junction();
        // The eastbound junction lanelet leaves east (12) or turns north (15).
        m.lanelets[6].following.push(15);
        m.lanelets
            .push(lane(15, [7.2, -1.6], [7.2, 50.0], &[], &[]));
        let c = m.choose("1-straight").unwrap();
        let d = m
            .derive(&c, &["t.csv".into()], None, 1.0, String::new())
            .unwrap();
        let ends: Vec<[f64; 2]> = d.file.lanes.iter().map(|l| *l.last().unwrap()).collect();
        assert_eq!(ends, [[60.0, -1.6], [7.2, 50.0]]);
    }

    #[test]
    fn tracks_off_the_lanes_are_measured() {
        let m = junction();
        let on: Vec<Vec2> = (0..10).map(|i| Vec2::new(-50.0 + i as f64, -1.6)).collect();
        assert!(m.fit(&on).unwrap().0 < 1e-9);
        let off: Vec<Vec2> = on.iter().map(|p| Vec2::new(p.x, p.y - 6.0)).collect();
        assert!(m.fit(&off).unwrap().0 > 4.0);
    }
}
