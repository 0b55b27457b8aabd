//! `xfer import interaction` on lanelet2 maps whose true geometry is known:
//! the SUMO `left` task's own network written out as a lanelet2 map by
//! lanelet2 itself (tests/fixtures/sumo_to_lanelet2.py, with half of the
//! lanelets' boundaries drawn against the driving direction), imported
//! back, and compared with the intersection file `xfer record` derives from
//! the same network; then simulated. Bad maps get exit 2 and a message.
use crate::common;
use std::ops::{Add, Sub};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use xfer::sim::geometry::{length, point_at, project, Vec2};
use xfer::sim::recording::IntersectionFile;

/// `xfer ARGS` in `dir`, with its map cache in `dir` too.
fn cached(dir: &Path, args: &[&str]) -> Output {
    common::xfer(dir)
        .env("XFER_CACHE", dir.join("cache"))
        .args(args)
        .output()
        .expect("run xfer")
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// Records `left` (which builds its SUMO network into dir/cache) and writes that network as a lanelet2 map.
fn left_map(dir: &Path, extra: &[&str]) -> (IntersectionFile, PathBuf) {
    let o = cached(
        dir,
        &[
            "record",
            "--out",
            "truth/left.yaml",
            "--seed",
            "1",
            "--seconds",
            "50",
        ],
    );
    assert!(o.status.success(), "{}", text(&o));
    let truth: IntersectionFile =
        serde_yaml::from_str(&std::fs::read_to_string(dir.join("truth/left.yaml")).unwrap())
            .unwrap();
    (truth, draw(dir, "left.osm", extra))
}

/// The `left` network recorded into dir/cache (by `left_map`) drawn as the
/// lanelet2 map dir/NAME, with the fixture writer's `extra` flags.
fn draw(dir: &Path, name: &str, extra: &[&str]) -> PathBuf {
    let nets: Vec<PathBuf> = std::fs::read_dir(dir.join("cache/nets"))
        .unwrap()
        .map(|e| e.unwrap().path().join("net.net.xml"))
        .filter(|p| p.exists())
        .collect();
    assert_eq!(nets.len(), 1, "{nets:?}");
    let map = dir.join(name);
    let script = common::root().join("tests/fixtures/sumo_to_lanelet2.py");
    let mut args = vec![
        script.to_string_lossy().into_owned(),
        nets[0].to_string_lossy().into_owned(),
        map.to_string_lossy().into_owned(),
        "--ego-edge".into(),
        "s_in".into(),
    ];
    args.extend(extra.iter().map(|s| s.to_string()));
    let o = Command::new(common::python()).args(&args).output().unwrap();
    assert!(o.status.success(), "{}", text(&o));
    map
}

fn line(v: &[[f64; 2]]) -> Vec<Vec2> {
    v.iter().map(|p| Vec2::new(p[0], p[1])).collect()
}

/// The largest distance from points of `a` (every 0.5 m) to the polyline `b`.
fn one_way(a: &[Vec2], b: &[Vec2]) -> f64 {
    let n = (length(a) / 0.5) as usize;
    (0..=n)
        .map(|i| project(b, point_at(a, i as f64 * 0.5)).0)
        .fold(0.0, f64::max)
}

/// Where `path` leaves `zone` for the last time, as arc length.
fn zone_exit(path: &[Vec2], zone: &[Vec2]) -> f64 {
    let n = (length(path) / 0.1) as usize;
    (0..=n)
        .map(|i| i as f64 * 0.1)
        .filter(|s| xfer::sim::geometry::inside(zone, point_at(path, *s)))
        .fold(0.0, f64::max)
}

/// "success 93.0% …" rates of `xfer sim`'s output: (success, collision).
fn rates(o: &Output) -> (f64, f64) {
    let s = text(o);
    let pct = |word: &str| -> f64 {
        let i = s
            .find(word)
            .unwrap_or_else(|| panic!("no `{word}` in:\n{s}"));
        let rest = &s[i + word.len()..];
        let num: String = rest
            .trim_start_matches([' ', ':'])
            .chars()
            .take_while(|c| c.is_ascii_digit() || *c == '.')
            .collect();
        num.parse()
            .unwrap_or_else(|_| panic!("no rate after `{word}` in:\n{s}"))
    };
    (pct("success"), pct("collision"))
}

#[test]
fn a_sumo_task_written_as_a_lanelet2_map_imports_back_as_its_geometry() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (truth, map) = left_map(d, &[]);
    let map = map.to_string_lossy().into_owned();

    // Listing finds the three manoeuvres of the yielding approach.
    let o = cached(d, &["import", "interaction", &map]);
    assert!(o.status.success(), "{}", text(&o));
    let listing = text(&o);
    for turn in ["-left ", "-straight ", "-right "] {
        assert!(
            listing.contains(turn) && listing.contains("yield (right of way)"),
            "{listing}"
        );
    }
    // With a picture of each: its path, zone and crossing lanes.
    let o = cached(d, &["import", "interaction", &map, "--pictures", "pics"]);
    assert!(o.status.success(), "{}", text(&o));
    for turn in ["left", "straight", "right"] {
        let svg = std::fs::read_to_string(d.join(format!("pics/1057-{turn}.svg")))
            .unwrap_or_else(|e| panic!("{turn}: {e}\n{}", text(&o)));
        assert!(
            svg.contains("conflict-zone")
                && svg.contains(&format!("1057-{turn}: {turn} from lanelet 1057")),
            "{svg}"
        );
    }

    let o = cached(
        d,
        &[
            "import",
            "interaction",
            &map,
            "--approach",
            "left",
            "--tracks",
            "truth/left.csv",
            "--out",
            "imported",
        ],
    );
    assert!(o.status.success(), "{}", text(&o));
    let got: IntersectionFile =
        serde_yaml::from_str(&std::fs::read_to_string(d.join("imported/left.yaml")).unwrap())
            .unwrap();

    // The stop line and the heading there.
    let (dx, dy) = (
        got.stop_line.x - truth.stop_line.x,
        got.stop_line.y - truth.stop_line.y,
    );
    assert!(
        dx.hypot(dy) < 0.05,
        "stop line {:?} vs {:?}",
        got.stop_line,
        truth.stop_line
    );
    assert!(
        (got.stop_line.psi_rad - truth.stop_line.psi_rad).abs() < 0.01,
        "heading {:?} vs {:?}",
        got.stop_line,
        truth.stop_line
    );
    // The path through the junction, both ways over the truth's length.
    let (gp, tp) = (line(&got.ego_path), line(&truth.ego_path));
    let tp_len = length(&tp);
    let gp_cut: Vec<Vec2> = {
        let n = (tp_len.min(length(&gp)) / 0.5) as usize;
        (0..=n).map(|i| point_at(&gp, i as f64 * 0.5)).collect()
    };
    assert!(
        one_way(&gp_cut, &tp) < 0.1 && one_way(&tp, &gp) < 0.1,
        "paths differ: {:?} vs {:?}",
        got.ego_path,
        truth.ego_path
    );
    // Every lane of crossing traffic is there, near the junction.
    for t in &truth.lanes {
        let near: Vec<Vec2> = line(t).into_iter().filter(|p| p.x.abs() <= 40.0).collect();
        assert!(
            got.lanes.iter().any(|g| one_way(&near, &line(g)) < 0.1),
            "lane {t:?} not among {:?}",
            got.lanes
        );
    }
    assert_eq!(
        got.turn_speed, truth.turn_speed,
        "the turn speed is the junction lane's speed limit"
    );
    // The zone ends where the task's does along the path, within a metre.
    let (ge, te) = (
        zone_exit(&gp, &line(&got.conflict_zone)),
        zone_exit(&tp, &line(&truth.conflict_zone)),
    );
    assert!(
        (ge - te).abs() < 1.0,
        "zone exits at {ge:.2} m vs the task's {te:.2} m"
    );
    assert!(!got.synthetic && got.labels.is_none() && got.window.is_none());

    // A split in time: two files on the same tracks, train first, sharing no traffic.
    let o = cached(
        d,
        &[
            "import",
            "interaction",
            &map,
            "--approach",
            "1057-left",
            "--tracks",
            "truth/left.csv",
            "--out",
            "split",
            "--split",
            "0.5",
            "--spec",
            "split/section5.yaml",
        ],
    );
    assert!(o.status.success(), "{}", text(&o));
    // The Section 5 spec names the pair and plans: 3 seeds of 7 stages, nothing done yet.
    let o = cached(d, &["plan", "split/section5.yaml", "--db", "plan.sqlite"]);
    assert!(o.status.success(), "{}", text(&o));
    let spec = std::fs::read_to_string(d.join("split/section5.yaml")).unwrap();
    assert!(
        spec.contains("real_train: left-train.yaml")
            && spec.contains("real_test: left-test.yaml")
            && spec.contains("sim_from_real"),
        "{spec}"
    );
    let read = |n: &str| {
        serde_yaml::from_str::<IntersectionFile>(
            &std::fs::read_to_string(d.join("split").join(n)).unwrap(),
        )
        .unwrap()
    };
    let (train, test) = (read("left-train.yaml"), read("left-test.yaml"));
    let ([a, m], [m2, z]) = (train.window.unwrap(), test.window.unwrap());
    assert!(
        a < m && m == m2 && m2 < z && z - a > 45_000,
        "{:?} {:?}",
        train.window,
        test.window
    );
    assert_eq!(train.ego_path, got.ego_path);
    let o = cached(
        d,
        &[
            "import",
            "interaction",
            &map,
            "--approach",
            "1057-left",
            "--tracks",
            "truth/left.csv",
            "--out",
            "split2",
            "--split",
            "1.5",
        ],
    );
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));

    // The mask is the ego's own lane behind the stop line.
    let (stop, heading) = (
        Vec2::new(got.stop_line.x, got.stop_line.y),
        Vec2::new(got.stop_line.psi_rad.cos(), got.stop_line.psi_rad.sin()),
    );
    let behind = |m: f64| stop.sub(heading.scale(m));
    assert_eq!(got.mask.len(), 1, "{:?}", got.mask);
    let mask = line(&got.mask[0]);
    assert!(
        xfer::sim::geometry::inside(&mask, behind(10.0))
            && !xfer::sim::geometry::inside(&mask, stop.add(heading.scale(1.0))),
        "{mask:?}"
    );

    // A scene as INTERACTION ships it: vehicle_tracks_000.csv with a car queued on the
    // ego's approach, and pedestrian_tracks_000.csv beside it (no heading or size).
    std::fs::create_dir_all(d.join("scene")).unwrap();
    let mut csv = std::fs::read_to_string(d.join("truth/left.csv")).unwrap();
    let q = behind(10.0);
    for f in 1..=500u64 {
        csv.push_str(&format!(
            "9999,{f},{},car,{:.3},{:.3},0,0,{:.4},4.5,1.8\n",
            f * 100,
            q.x,
            q.y,
            got.stop_line.psi_rad
        ));
    }
    std::fs::write(d.join("scene/vehicle_tracks_000.csv"), csv).unwrap();
    let mut people = String::from("track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy\n");
    // Walking beside the road, 8 m to the left of the ego's lane.
    let left = Vec2::new(-heading.y, heading.x);
    for f in 1..=100u64 {
        let p = behind(30.0)
            .add(left.scale(8.0))
            .add(heading.scale(0.12 * f as f64));
        people.push_str(&format!(
            "P1,{f},{},pedestrian/bicycle,{:.3},{:.3},{:.3},{:.3}\n",
            f * 100,
            p.x,
            p.y,
            1.2 * heading.x,
            1.2 * heading.y
        ));
    }
    std::fs::write(d.join("scene/pedestrian_tracks_000.csv"), people).unwrap();
    let o = cached(
        d,
        &[
            "import",
            "interaction",
            &map,
            "--approach",
            "left",
            "--tracks",
            "scene/vehicle_tracks_000.csv",
            "--out",
            "scene_out",
        ],
    );
    let s = text(&o);
    assert!(
        o.status.success()
            && s.contains("with scene/pedestrian_tracks_000.csv")
            && s.contains("masked: 1 track(s)"),
        "{s}"
    );

    let scene: IntersectionFile = serde_yaml::from_str(
        &std::fs::read_to_string(d.join("scene_out/vehicle_tracks_000.yaml")).unwrap(),
    )
    .unwrap();
    assert_eq!(
        scene.tracks,
        [
            PathBuf::from("../scene/vehicle_tracks_000.csv"),
            PathBuf::from("../scene/pedestrian_tracks_000.csv")
        ]
    );
    let o = cached(
        d,
        &[
            "sim",
            "scene_out/vehicle_tracks_000.yaml",
            "--policy",
            "ttc",
            "--episodes",
            "20",
            "--seed",
            "0",
        ],
    );
    assert!(
        o.status.success() && text(&o).contains("block-bootstrap intervals over"),
        "{}",
        text(&o)
    );

    // It runs: the TTC baseline collides less than going blind on the same episodes.
    let file = "imported/left.yaml";
    let ttc = cached(
        d,
        &[
            "sim",
            file,
            "--policy",
            "ttc",
            "--episodes",
            "60",
            "--seed",
            "0",
        ],
    );
    let go = cached(
        d,
        &[
            "sim",
            file,
            "--policy",
            "go",
            "--episodes",
            "60",
            "--seed",
            "0",
        ],
    );
    assert!(
        ttc.status.success() && go.status.success(),
        "{}\n{}",
        text(&ttc),
        text(&go)
    );
    let ((ts, tc), (_, gc)) = (rates(&ttc), rates(&go));
    assert!(
        tc < gc && ts > 50.0,
        "ttc {ts}% success / {tc}% collisions vs go {gc}% collisions\n{}\n{}",
        text(&ttc),
        text(&go)
    );
}

#[test]
fn an_all_way_stop_is_a_controlled_approach_too() {
    let dir = tempfile::tempdir().unwrap();
    let (_, map) = left_map(dir.path(), &["--all-way-stop"]);
    let o = cached(
        dir.path(),
        &["import", "interaction", &map.to_string_lossy()],
    );
    let s = text(&o);
    assert!(
        o.status.success() && s.contains("all-way stop") && s.contains("-left "),
        "{s}"
    );
}

#[test]
fn bad_maps_are_refused_with_what_is_wrong() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (_, map) = left_map(d, &[]);
    let osm = std::fs::read_to_string(&map).unwrap();
    let mut cases: Vec<(&str, String, &str)> = Vec::new();
    // OSM, but not lanelet2: nodes and no lanelet relations.
    let plain: String = osm
        .lines()
        .filter(|l| {
            !l.contains("relation")
                && !l.trim_start().starts_with("<member")
                && !l.contains("k=\"type\" v=\"lanelet\"")
        })
        .collect::<Vec<_>>()
        .join("\n");
    cases.push(("plain.osm", plain, "not a lanelet2 map"));
    // Not OSM at all.
    cases.push(("table.osm", "track_id,frame_id\n1,2\n".into(), "osm"));
    // No right-of-way element and no junction: nothing to yield at.
    let no_junction = std::fs::read_to_string(draw(
        d,
        "no_junction.osm",
        &["--no-regulatory", "--no-junction"],
    ))
    .unwrap();
    cases.push((
        "no_rule.osm",
        no_junction,
        "no stop- or yield-controlled approach",
    ));
    for (name, body, expect) in cases {
        std::fs::write(d.join(name), body).unwrap();
        let o = cached(d, &["import", "interaction", name]);
        let s = text(&o);
        assert_eq!(o.status.code(), Some(2), "{name}: {s}");
        assert!(
            s.to_lowercase().contains(&expect.to_lowercase()),
            "{name}: expected `{expect}` in:\n{s}"
        );
    }
    // A missing file, and --out without a choice.
    let o = cached(d, &["import", "interaction", "missing.osm"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("no such file"), "{}", text(&o));
    let o = cached(
        d,
        &[
            "import",
            "interaction",
            &map.to_string_lossy(),
            "--tracks",
            "truth/left.csv",
            "--out",
            "x",
        ],
    );
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("--out needs --approach"), "{}", text(&o));
    assert!(!d.join("x").exists(), "nothing written");
    // Flags that only mean something with --out are refused without it.
    let o = cached(
        d,
        &[
            "import",
            "interaction",
            &map.to_string_lossy(),
            "--split",
            "0.5",
        ],
    );
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("--split need --out"), "{}", text(&o));
    // A split whose test part cannot hold one episode: refused, and nothing is left behind.
    let o = cached(
        d,
        &[
            "import",
            "interaction",
            &map.to_string_lossy(),
            "--approach",
            "left",
            "--tracks",
            "truth/left.csv",
            "--out",
            "short",
            "--split",
            "0.9",
        ],
    );
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(
        text(&o).contains("shorter than one episode"),
        "{}",
        text(&o)
    );
    assert!(
        !d.join("short").exists(),
        "nothing written: {:?}",
        std::fs::read_dir(d.join("short")).map(|r| r.count())
    );
}

/// The OSM text without the relations whose tags include `subtype` = `which`,
/// and without the lanelets' references to them.
fn strip_relations(osm: &str, which: &str) -> String {
    let mut kept: Vec<&str> = Vec::new();
    let mut removed: Vec<String> = Vec::new();
    let mut block: Vec<&str> = Vec::new();
    let mut inside = false;
    for l in osm.lines() {
        let t = l.trim_start();
        if t.starts_with("<relation") && !t.ends_with("/>") {
            inside = true;
            block.clear();
        }
        if !inside {
            kept.push(l);
            continue;
        }
        block.push(l);
        if t.starts_with("</relation>") {
            inside = false;
            if block.iter().any(|b| b.contains(&format!("v=\"{which}\""))) {
                let id = block[0]
                    .split("id=\"")
                    .nth(1)
                    .and_then(|r| r.split('"').next())
                    .expect("relation id");
                removed.push(format!("ref=\"{id}\""));
            } else {
                kept.extend(block.iter().copied());
            }
        }
    }
    kept.into_iter()
        .filter(|l| {
            !(l.contains("<member")
                && l.contains("type=\"relation\"")
                && removed.iter().any(|r| l.contains(r.as_str())))
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// The intersection file `xfer import` writes for `left` on `map` into dir/OUT/left.yaml, and its output.
fn import_left(dir: &Path, map: &Path, out: &str, extra: &[&str]) -> (IntersectionFile, String) {
    let map = map.to_string_lossy().into_owned();
    let mut args = vec![
        "import",
        "interaction",
        &map,
        "--approach",
        "left",
        "--tracks",
        "truth/left.csv",
        "--out",
        out,
    ];
    args.extend(extra);
    let o = cached(dir, &args);
    assert!(o.status.success(), "{}", text(&o));
    let file = std::fs::read_to_string(dir.join(out).join("left.yaml")).unwrap();
    (serde_yaml::from_str(&file).unwrap(), text(&o))
}

#[test]
fn borders_split_into_ways_and_unreadable_areas_import_as_the_clean_map_does() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (_, clean) = left_map(d, &[]);
    let real = draw(d, "real.osm", &["--split-borders", "--broken-area"]);
    let drawn = std::fs::read_to_string(&real).unwrap();
    assert!(
        drawn.matches("role=\"left\"").count() > drawn.matches("type=\"lanelet\"").count(),
        "the fixture splits borders"
    );

    // Listed, with each repair and the area named.
    let o = cached(d, &["import", "interaction", &real.to_string_lossy()]);
    let s = text(&o);
    assert!(o.status.success(), "{s}");
    let repairs = s
        .lines()
        .filter(|l| l.starts_with("repaired: lanelet "))
        .count();
    assert!(repairs >= 8, "{s}");
    for ways in ["from 2 ways", "from 3 ways", "from 4 ways"] {
        assert!(s.contains(ways), "no `{ways}` in:\n{s}");
    }
    assert!(
        s.contains("warning: area") && s.contains("3 outer rings") && s.contains("left out"),
        "{s}"
    );
    assert!(
        s.contains("-left ") && s.contains("yield (right of way)"),
        "{s}"
    );

    // Imported, it is the clean map's intersection file, and says what was repaired.
    let (want, _) = import_left(d, &clean, "clean", &[]);
    let (got, out) = import_left(d, &real, "real", &[]);
    // The same lines, though the split borders carry extra points (collinear: JOSM's split nodes).
    let same = |a: &[[f64; 2]], b: &[[f64; 2]]| {
        one_way(&line(a), &line(b)) < 0.01 && one_way(&line(b), &line(a)) < 0.01
    };
    assert_eq!(got.stop_line, want.stop_line);
    assert!(
        same(&got.ego_path, &want.ego_path),
        "{:?}\n{:?}",
        got.ego_path,
        want.ego_path
    );
    assert!(
        same(&got.conflict_zone, &want.conflict_zone),
        "{:?}\n{:?}",
        got.conflict_zone,
        want.conflict_zone
    );
    assert_eq!(got.lanes.len(), want.lanes.len());
    for (g, w) in got.lanes.iter().zip(&want.lanes) {
        assert!(same(g, w), "{g:?}\n{w:?}");
    }
    assert_eq!(got.mask.len(), want.mask.len());
    for (g, w) in got.mask.iter().zip(&want.mask) {
        assert!(same(g, w), "{g:?}\n{w:?}");
    }
    assert!(
        got.source.contains("repaired before lanelet2 read it"),
        "{}",
        got.source
    );
    assert!(
        out.contains("recorded vehicles that enter the conflict zone"),
        "{out}"
    );
}

#[test]
fn borders_that_cannot_be_repaired_are_refused_by_id_and_a_lanelet2_crash_is_reported() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    left_map(d, &[]);
    // Ways that leave a gap, and a lanelet with no right border: refused before lanelet2 reads them.
    for (flag, expect) in [
        ("--unchained", "do not chain end to end"),
        ("--no-right-border", "has no right border"),
    ] {
        let map = draw(d, &format!("{}.osm", &flag[2..]), &[flag]);
        let o = cached(d, &["import", "interaction", &map.to_string_lossy()]);
        let s = text(&o);
        assert_eq!(o.status.code(), Some(2), "{flag}: {s}");
        assert!(
            s.contains(expect) && s.contains("lanelet 1057"),
            "{flag}: {s}"
        );
    }
    // Without xfer's checks, lanelet2's own routing graph crashes on the lanelet
    // without a right border: the crash is the reader's process's, and xfer says so.
    let map = draw(d, "crash.osm", &["--no-right-border"]);
    let o = cached(
        d,
        &[
            "import",
            "interaction",
            &map.to_string_lossy(),
            "--unchecked",
        ],
    );
    let s = text(&o);
    assert_eq!(o.status.code(), Some(2), "never a signal: {s}");
    assert!(
        s.contains("lanelet2 crashed with signal")
            && s.contains("routing graph")
            && s.contains("right border"),
        "{s}"
    );
}

#[test]
fn an_approach_merging_upstream_is_a_crossing_lane_and_every_vehicle_is_seen() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (truth, _) = left_map(d, &[]);
    let merged = draw(d, "merge.osm", &["--merge", MERGE_EDGE]);
    let (got, out) = import_left(d, &merged, "merged", &[]);
    // Both branches into the merged lane reach the junction as lanes of their own.
    assert_eq!(got.lanes.len(), truth.lanes.len() + 1, "{:?}", got.lanes);
    let line = out
        .lines()
        .find(|l| l.contains("recorded vehicles that enter the conflict zone"))
        .unwrap_or_else(|| panic!("no coverage line in:\n{out}"));
    let n: Vec<usize> = line
        .split_whitespace()
        .filter_map(|w| w.parse().ok())
        .collect();
    assert!(n[1] >= 3 && n[0] == n[1], "{line}\n{out}");
    assert!(!out.contains("warning: "), "{out}");
}

/// The `left` task's incoming edge from the west, which the ego crosses first.
const MERGE_EDGE: &str = "we_in";

#[test]
fn an_uncontrolled_junction_has_its_approaches_from_geometry() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (_, map) = left_map(d, &[]);
    // Stop lines kept, every right-of-way element gone (as INTERACTION's VA).
    let bare = strip_relations(&std::fs::read_to_string(&map).unwrap(), "right_of_way");
    std::fs::write(d.join("bare.osm"), bare).unwrap();
    for name in ["bare.osm", "drawn.osm"] {
        if name == "drawn.osm" {
            draw(d, name, &["--no-regulatory"]);
        }
        let o = cached(d, &["import", "interaction", name]);
        let s = text(&o);
        assert!(o.status.success(), "{name}: {s}");
        assert!(
            s.contains("uncontrolled (from geometry)")
                && s.contains("approaches come from geometry"),
            "{name}: {s}"
        );
        // All three arms of the T enter the junction.
        let approaches: std::collections::BTreeSet<&str> = s
            .lines()
            .filter(|l| l.contains("uncontrolled (from geometry)"))
            .filter_map(|l| l.split_whitespace().nth(1))
            .collect();
        assert_eq!(approaches.len(), 3, "{name}: {s}");
    }
}

#[test]
fn tracks_far_off_the_map_are_refused_and_each_half_counts_its_own() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (_, map) = left_map(d, &[]);
    let map = map.to_string_lossy().into_owned();
    // Every x moved 500 m east.
    let csv = std::fs::read_to_string(d.join("truth/left.csv")).unwrap();
    let mut lines = csv.lines();
    let header = lines.next().unwrap();
    let x = header.split(',').position(|c| c == "x").unwrap();
    let mut shifted = vec![header.to_owned()];
    for l in lines {
        let mut f: Vec<String> = l.split(',').map(str::to_owned).collect();
        f[x] = format!("{}", f[x].parse::<f64>().unwrap() + 500.0);
        shifted.push(f.join(","));
    }
    std::fs::write(d.join("truth/shifted.csv"), shifted.join("\n") + "\n").unwrap();
    let args = |out: &'static str| {
        vec![
            "import".to_owned(),
            "interaction".into(),
            map.clone(),
            "--approach".into(),
            "left".into(),
            "--tracks".into(),
            "truth/shifted.csv".into(),
            "--out".into(),
            out.into(),
        ]
    };
    let a = args("off");
    let o = cached(d, &a.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(
        text(&o).contains("far beyond any lane's width"),
        "{}",
        text(&o)
    );
    assert!(!d.join("off").exists(), "nothing written");
    let mut a = args("forced");
    a.push("--force".into());
    let o = cached(d, &a.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(o.status.success(), "{}", text(&o));
    assert!(d.join("forced/shifted.yaml").exists());

    // A split: each half prints its own tracks and rows, which add up to at least the whole.
    let o = cached(
        d,
        &[
            "import",
            "interaction",
            &map,
            "--approach",
            "left",
            "--tracks",
            "truth/left.csv",
            "--out",
            "halves",
            "--split",
            "0.5",
        ],
    );
    let s = text(&o);
    assert!(o.status.success(), "{s}");
    let counts: Vec<(usize, usize)> = s
        .lines()
        .filter(|l| l.starts_with("wrote ") && l.contains(" tracks, "))
        .map(|l| {
            let before = |word: &str| -> usize {
                let head = &l[..l.find(word).unwrap()];
                head.rsplit(' ').next().unwrap().parse().unwrap()
            };
            (before(" tracks, "), before(" rows, "))
        })
        .collect();
    assert_eq!(counts.len(), 2, "{s}");
    assert_ne!(counts[0], counts[1], "{s}");
    let whole = std::fs::read_to_string(d.join("truth/left.csv"))
        .unwrap()
        .lines()
        .count()
        - 1;
    assert!(
        counts[0].1 + counts[1].1 >= whole && counts[0].1 < whole,
        "{counts:?} of {whole}\n{s}"
    );
}

#[test]
fn several_tracks_files_train_and_test_and_the_section5_spec_uses_every_one() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (_, map) = left_map(d, &[]);
    for (name, seed) in [("second", "2"), ("third", "3")] {
        let out = format!("truth/{name}.yaml");
        let o = cached(
            d,
            &["record", "--out", &out, "--seed", seed, "--seconds", "50"],
        );
        assert!(o.status.success(), "{}", text(&o));
    }
    let o = cached(
        d,
        &[
            "import",
            "interaction",
            &map.to_string_lossy(),
            "--approach",
            "left",
            "--tracks",
            "truth/left.csv",
            "--tracks",
            "truth/second.csv",
            "--test-tracks",
            "truth/third.csv",
            "--out",
            "multi",
            "--spec",
            "multi/section5.yaml",
        ],
    );
    let s = text(&o);
    assert!(o.status.success(), "{s}");
    for f in ["left", "second", "third"] {
        assert!(d.join(format!("multi/{f}.yaml")).exists(), "{f}: {s}");
    }
    let spec = std::fs::read_to_string(d.join("multi/section5.yaml")).unwrap();
    for want in [
        "real_left: left.yaml",
        "real_second: second.yaml",
        "real_test: third.yaml",
        "rec: [real_left, real_second]",
        "curve_on: [rec, real_test]",
        "init: \"real_scratch[rec]\"",
        "evaluate: { policy: go, task: rec }",
        "for_each: { rec: [real_left, real_second, real_test] }",
    ] {
        assert!(spec.contains(want), "no `{want}` in:\n{spec}");
    }
    // Every net trained on a recording is evaluated on it and on the test one.
    let o = cached(d, &["plan", "multi/section5.yaml", "--db", "plan.sqlite"]);
    let plan = text(&o);
    assert!(o.status.success(), "{plan}");
    assert!(
        plan.contains("real_finetune[source=left,rec=real_second]")
            && plan.contains("real_scratch_direct[rec=real_left]")
            && plan.contains("real_go[rec=real_test]")
            && plan.contains("real_ttc[rec=real_second]"),
        "{plan}"
    );
    // --spec with neither a split nor test tracks has nothing to test on.
    let o = cached(
        d,
        &[
            "import",
            "interaction",
            &map.to_string_lossy(),
            "--approach",
            "left",
            "--tracks",
            "truth/left.csv",
            "--out",
            "none",
            "--spec",
            "none/s.yaml",
        ],
    );
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("--test-tracks"), "{}", text(&o));
}
