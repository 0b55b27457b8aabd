//! `xfer import interaction`: an INTERACTION lanelet2 map (`.osm`) and its
//! track files in, ready intersection files out. lanelet2 itself reads the
//! map (projection, lanelet directions and centrelines, routing graph,
//! regulatory elements) through the embedded CPython (`lanelet2_map.py`), in a
//! child process, after `osm_repair.py` has repaired what real maps contain
//! (`reader`); `xfer_core::sim::lane_map` derives the intersection file from what it
//! gives; the written files are then read back through the recording checks
//! that every run uses.
mod reader;

use std::path::{Path, PathBuf};

pub use reader::{child_main, read_map};

use crate::sim::coverage::{self, Coverage};
use crate::sim::env::Scene;
use crate::sim::geometry::Vec2;
use crate::sim::lane_map::{Candidate, Derived, LaneMap, LaneMapError, Turn};
use crate::sim::recording::{self, Bounds, Recording, RecordingError};
use crate::sim::render;
use crate::sim::SimParams;

/// Tracks whose median distance to the nearest lane centreline is above this
/// are reported: a wrong projection or the wrong map (m).
pub const FIT_WARNING_M: f64 = 1.5;
/// Tracks whose median distance to the nearest lane centreline is above
/// this, far beyond any lane's width, are refused (unless `--force`): they
/// belong to another map or another frame, and nothing can replay them (m).
pub const FIT_ERROR_M: f64 = 10.0;

/// What can go wrong importing.
#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    #[error("{0}")]
    BadMap(String),
    #[error("lanelet2 {how} while {stage}, reading the map {map}; xfer itself is unharmed and nothing was written{said}\n  (hint: lanelet2 cannot read this map as it is; the messages above are lanelet2's own, and the map's primitives they name are what to look at or fix in JOSM)", map = map.display(), said = if said.is_empty() { String::new() } else { format!("\n  what the reader said before:{said}") })]
    Crashed {
        map: PathBuf,
        /// "crashed with signal 11 (Segmentation fault)".
        how: String,
        stage: String,
        /// The loader's messages and the child's last lines, each on a line "\n  - …".
        said: String,
    },
    #[error("lanelet2 failed inside Python: {0}\n  (hint: run ./xfer or ./test.sh, which install lanelet2 into .venv)")]
    Python(String),
    #[error("the map reader gave data xfer cannot read: {0}")]
    Schema(String),
    #[error("in the map {map}")]
    Derive {
        map: PathBuf,
        #[source]
        source: LaneMapError,
    },
    #[error("--out needs --approach: pick one of the manoeuvres listed above (e.g. --approach {example})")]
    NoChoice { example: String },
    #[error("--out needs at least one --tracks file (INTERACTION's vehicle_tracks_*.csv)")]
    NoTracks,
    #[error(
        "--split {0}: the train fraction must lie strictly between 0 and 1 (e.g. --split 0.5)"
    )]
    Split(f64),
    #[error(
        "--spec needs test recordings: the Section 5 spec trains on the --tracks files and tests on others (e.g. --split 0.5, or --test-tracks vehicle_tracks_001.csv)"
    )]
    SpecNeedsSplit,
    #[error(
        "{0} need --out: without it, import only lists the manoeuvres\n  (hint: add --out DIR)"
    )]
    NeedsOut(String),
    #[error("two tracks files are named {0}: their intersection files would overwrite each other\n  (hint: import them into different --out folders)")]
    SameName(String),
    #[error("{0}\n  (hint: with --split, each part must hold one episode: use a larger or smaller fraction, or a longer tracks file)")]
    Short(String),
    #[error("cannot read the tracks {path}")]
    Tracks {
        path: PathBuf,
        #[source]
        source: RecordingError,
    },
    #[error("the tracks {tracks} sit {median:.1} m from the lane centrelines of {map} (median; 90%: {p90:.1} m), far beyond any lane's width: they are not tracks of this map, or not in its frame; nothing was written\n  (hint: INTERACTION's tracks are in lanelet2's UtmProjector frame with origin lat = lon = 0: give the map of the same scenario; --force writes them anyway)", tracks = tracks.display(), map = map.display())]
    OffMap {
        tracks: PathBuf,
        map: PathBuf,
        median: f64,
        p90: f64,
    },
    #[error("the written intersection file does not pass the recording checks")]
    Check(#[source] RecordingError),
    #[error("cannot write {path}: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
}

impl ImportError {
    /// Bad input (exit 2) unless Python itself failed, the reader and xfer disagree, or a file could not be written.
    pub fn is_bad_input(&self) -> bool {
        !matches!(
            self,
            ImportError::Python(_) | ImportError::Schema(_) | ImportError::Write { .. }
        )
    }
}

/// The rows of a scene's tracks files: the positions of its vehicles (not
/// its pedestrians and cyclists, who keep off the lane centrelines), the
/// extent of all rows, and their first and last timestamp_ms.
fn track_points(files: &[PathBuf]) -> Result<(Vec<Vec2>, Bounds, [u64; 2]), ImportError> {
    let mut rows = Vec::new();
    for path in files {
        let text = std::fs::read_to_string(path).map_err(|source| ImportError::Tracks {
            path: path.to_owned(),
            source: RecordingError::Read {
                path: path.to_owned(),
                source,
            },
        })?;
        // No bounds yet: the real bounds come from the map and these rows.
        rows.extend(recording::parse_tracks(path, &text, None).map_err(|problems| ImportError::Tracks {
            path: path.to_owned(),
            source: RecordingError::Invalid {
                file: path.to_owned(),
                problems,
                hint: "INTERACTION's vehicle_tracks_*.csv have the header track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy,psi_rad,length,width; its pedestrian_tracks_*.csv the same without psi_rad,length,width",
            },
        })?);
    }
    let all: Vec<Vec2> = rows.iter().map(|r| Vec2::new(r.x, r.y)).collect();
    let fold = |f: fn(&Vec2) -> f64| {
        all.iter()
            .map(f)
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
                (lo.min(v), hi.max(v))
            })
    };
    let (x, y) = (fold(|p| p.x), fold(|p| p.y));
    let times = [
        rows.iter().map(|r| r.timestamp_ms).min().unwrap_or(0),
        rows.iter().map(|r| r.timestamp_ms).max().unwrap_or(0),
    ];
    let vehicles = rows
        .iter()
        .filter(|r| coverage::is_vehicle(&r.agent_type))
        .map(|r| Vec2::new(r.x, r.y))
        .collect();
    Ok((
        vehicles,
        Bounds {
            x: [x.0, x.1],
            y: [y.0, y.1],
        },
        times,
    ))
}

/// The tracks files given, grouped into scenes: INTERACTION's
/// `vehicle_tracks_NNN.csv` goes with `pedestrian_tracks_NNN.csv` — the one
/// given, or else the one beside it if there is one. Any other file is a
/// scene of its own.
pub fn scenes(tracks: &[PathBuf]) -> Vec<Vec<PathBuf>> {
    let number = |p: &Path, prefix: &str| -> Option<String> {
        let name = p.file_name()?.to_str()?;
        name.strip_prefix(prefix)?
            .strip_suffix(".csv")
            .map(str::to_owned)
    };
    let mut out: Vec<Vec<PathBuf>> = Vec::new();
    for t in tracks {
        if let Some(n) = number(t, "pedestrian_tracks_") {
            // Joins the vehicle file of its number, if that was given too.
            if tracks
                .iter()
                .any(|v| number(v, "vehicle_tracks_").as_ref() == Some(&n))
            {
                continue;
            }
        }
        let mut scene = vec![t.clone()];
        if let Some(n) = number(t, "vehicle_tracks_") {
            let given = tracks
                .iter()
                .find(|p| number(p, "pedestrian_tracks_").as_ref() == Some(&n))
                .cloned();
            let beside = t.with_file_name(format!("pedestrian_tracks_{n}.csv"));
            scene.extend(given.or_else(|| beside.is_file().then_some(beside)));
        }
        out.push(scene);
    }
    out
}

/// A manoeuvre's picture, or why it cannot be imported.
pub type Picture = (String, Result<PathBuf, LaneMapError>);

/// Draws each manoeuvre as `xfer sim --render` would draw its first
/// decision (the ego path, the conflict zone, the crossing lanes, in the ego
/// frame, no traffic) into `dir/<id>.svg`; a manoeuvre that cannot be
/// derived gets the reason instead.
pub fn pictures(
    m: &LaneMap,
    candidates: &[Candidate],
    dir: &Path,
) -> Result<Vec<Picture>, ImportError> {
    std::fs::create_dir_all(dir).map_err(|source| ImportError::Write {
        path: dir.to_owned(),
        source,
    })?;
    let params = SimParams::default();
    let mut out = Vec::new();
    for c in candidates {
        let drawn = m
            .derive(c, &[], None, params.clear_margin, String::new())
            .map(|d| {
                let layout = crate::sim::recorded::intersection::layout(&d.file, &params);
                let title = format!(
                    "{}: {} from lanelet {} ({}), {:.0}°",
                    c.id,
                    c.turn.name(),
                    c.approach,
                    c.control,
                    c.angle_deg
                );
                render::svg(&title, &layout, &Scene::default(), params.speed_limit, None)
            });
        match drawn {
            Ok(svg) => {
                let path = dir.join(format!("{}.svg", c.id));
                std::fs::write(&path, svg).map_err(|source| ImportError::Write {
                    path: path.clone(),
                    source,
                })?;
                out.push((c.id.clone(), Ok(path)));
            }
            Err(e) => out.push((c.id.clone(), Err(e))),
        }
    }
    Ok(out)
}

/// The candidates as a table for the terminal.
pub fn describe(candidates: &[Candidate]) -> String {
    let mut s = format!(
        "{:<18} {:<9} {:<28} {:>7}  lanelets\n",
        "manoeuvre", "approach", "control", "turn"
    );
    for c in candidates {
        let ids: Vec<String> = c.lanelets.iter().map(i64::to_string).collect();
        s.push_str(&format!(
            "{:<18} {:<9} {:<28} {:>6.0}°  {}\n",
            c.id,
            c.approach,
            c.control,
            c.angle_deg,
            ids.join(" → ")
        ));
    }
    s
}

/// The path from `from_dir` to `target`, relative when both are relative or share a root.
fn relative_to(target: &Path, from_dir: &Path) -> PathBuf {
    // Canonical paths: `..` in either must not be kept as a component.
    let full = |p: &Path| std::fs::canonicalize(p).or_else(|_| std::path::absolute(p));
    let (Ok(t), Ok(f)) = (full(target), full(from_dir)) else {
        return target.to_owned();
    };
    let (tc, fc): (Vec<_>, Vec<_>) = (t.components().collect(), f.components().collect());
    let common = tc.iter().zip(&fc).take_while(|(a, b)| a == b).count();
    let mut out = PathBuf::new();
    for _ in common..fc.len() {
        out.push("..");
    }
    for c in &tc[common..] {
        out.push(c);
    }
    out
}

/// The simulated task of the paper closest to a manoeuvre.
pub fn sim_task(turn: Turn) -> &'static str {
    match turn {
        Turn::Left => "left",
        Turn::Straight => "forward",
        Turn::Right => "right",
        // No task turns back; a U-turn crosses the oncoming traffic as a left turn does.
        Turn::UTurn => "left",
    }
}

/// Learning-curve points of the simulated runs of the Section 5 spec.
const SIM_POINTS: &str = "[0, 100, 200, 300, 500, 700, 1000, 1500, 2000, 3000, 5000, 7000, 10000]";

/// The recording names of a Section 5 spec: `real_train` and `real_test` for
/// one pair, else `real_` and each file's stem without INTERACTION's
/// `vehicle_tracks_` (lowercase, `_` for anything but letters and digits:
/// `real_000_train`), so that the report names each recording after its file.
fn recording_names(files: &[PathBuf], single: &str) -> Vec<String> {
    if files.len() == 1 {
        return vec![single.to_owned()];
    }
    files
        .iter()
        .map(|f| {
            let stem = f
                .file_stem()
                .map_or_else(|| single.to_owned(), |s| s.to_string_lossy().into_owned());
            let stem = stem.strip_prefix("vehicle_tracks_").unwrap_or(&stem);
            let plain: String = stem
                .chars()
                .map(|c| {
                    if c.is_ascii_alphanumeric() {
                        c.to_ascii_lowercase()
                    } else {
                        '_'
                    }
                })
                .collect();
            format!("real_{plain}")
        })
        .collect()
}

/// The paper's Section 5 on imported recordings, as `experiments/full.yaml` runs it on the
/// shipped ones: sim-to-real (Fig. 5) and both real-to-sim findings. Every net trained on a
/// train recording is evaluated on it and on every test recording, so the report shows each
/// (train, test) pair.
pub fn section5_spec(
    spec: &Path,
    trains: &[PathBuf],
    tests: &[PathBuf],
    turn: Turn,
    source: &str,
) -> String {
    let dir = spec
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let (train_names, test_names) = (
        recording_names(trains, "real_train"),
        recording_names(tests, "real_test"),
    );
    let mut recordings = String::new();
    for (name, file) in train_names
        .iter()
        .zip(trains)
        .chain(test_names.iter().zip(tests))
    {
        recordings.push_str(&format!("  {name}: {}\n", relative_to(file, dir).display()));
    }
    let task = sim_task(turn);
    // One recording trained on: a stage without a variable (the spec the importer has always written).
    let (over, rec, of) = if train_names.len() == 1 {
        (String::new(), train_names[0].clone(), String::new())
    } else {
        (
            format!("rec: [{}]", train_names.join(", ")),
            "rec".to_owned(),
            ", rec".to_owned(),
        )
    };
    let each = |vars: &str| -> String {
        let all: Vec<&str> = [vars, over.as_str()]
            .into_iter()
            .filter(|v| !v.is_empty())
            .collect();
        if all.is_empty() {
            String::new()
        } else {
            format!("    for_each: {{ {} }}\n", all.join(", "))
        }
    };
    let curve_on = std::iter::once(rec.as_str())
        .chain(test_names.iter().map(String::as_str))
        .collect::<Vec<_>>()
        .join(", ");
    let scratch_ref = if of.is_empty() {
        "real_scratch".to_owned()
    } else {
        "\"real_scratch[rec]\"".to_owned()
    };
    let finetune_ref = format!("\"real_finetune[source{of}]\"");
    let pairs = train_names.len() * test_names.len();
    format!(
        "# The paper's Section 5 (Real Data) on {source}, written by `xfer import interaction --spec`:\n\
         # the `{task}` net pretrained in simulation, fine-tuned on each train recording against\n\
         # training there from scratch, both evaluated on it and on every test recording (Fig. 5:\n\
         # {pairs} train/test pair(s)); the recording-only nets fine-tuned on simulated `{task}`, and the\n\
         # recording nets applied directly to `{task}` (real-to-sim); blind go and TTC on every recording\n\
         # (the reference lines of Fig. 5). Three seeds, so that the findings can be decided.\n\
         #   ./xfer run {spec} --db db/section5.sqlite && ./xfer report --db db/section5.sqlite\n\
         recordings:\n{recordings}\
         seeds: [0, 1, 2]\n\
         defaults:\n  dqn: {{ eval_at: [0, 50, 100, 150, 200, 300, 400, 500, 700, 1000, 1500, 2000, 2500, 3000, 4000, 5000], eval_episodes: 100 }}\n\
         \x20 train: {{ checkpoint_every: 5000 }}\n  evaluate: {{ episodes: 200, seed: 0 }}\n\
         stages:\n\
         \x20 # Trained in simulation from scratch: the pretrained net, and the scratch curve for real-to-sim.\n\
         \x20 scratch:\n    for_each: {{ task: [{task}] }}\n    train: {{ task: task, iterations: 10000, dqn: {{ eval_at: {SIM_POINTS} }} }}\n\
         \x20 real_finetune:\n{fe_source}    train: {{ task: {rec}, iterations: 5000, init: \"scratch[source]\", curve_on: [{curve_on}] }}\n\
         \x20 real_scratch:\n{fe_rec}    train: {{ task: {rec}, iterations: 5000, curve_on: [{curve_on}] }}\n\
         \x20 sim_from_real:\n{fe_target}    train: {{ task: target, iterations: 10000, init: {scratch_ref}, dqn: {{ eval_at: {SIM_POINTS} }} }}\n\
         \x20 real_direct:\n{fe_source}    evaluate: {{ model: {finetune_ref}, task: source }}\n\
         \x20 real_scratch_direct:\n{fe_rec}    evaluate: {{ model: {scratch_ref}, task: {task} }}\n\
         \x20 # Blind go and TTC on every recording: Fig. 5's reference lines.\n\
         \x20 real_go:\n    for_each: {{ rec: [{all}] }}\n    evaluate: {{ policy: go, task: rec }}\n\
         \x20 real_ttc:\n    for_each: {{ rec: [{all}] }}\n    evaluate: {{ policy: ttc, task: rec }}\n",
        spec = spec.display(),
        fe_source = each(&format!("source: [{task}]")),
        fe_target = each(&format!("target: [{task}]")),
        fe_rec = each(""),
        all = train_names
            .iter()
            .chain(&test_names)
            .map(String::as_str)
            .collect::<Vec<_>>()
            .join(", "),
    )
}

/// One written intersection file and what was checked.
pub struct Imported {
    pub yaml: PathBuf,
    pub derived: Derived,
    /// Median and 90th percentile distance of the tracks to the lane centrelines, m.
    pub fit: Option<(f64, f64)>,
    pub recording: Recording,
    /// The tracks files it replays (a vehicle file and its pedestrians).
    pub files: Vec<PathBuf>,
    /// How many of the vehicles that enter the zone its crossing lanes see.
    pub coverage: Coverage,
    /// Which part of a tracks file it replays, and what the Section 5 spec makes of it.
    pub part: Part,
}

/// Which part of its tracks file a written intersection file replays.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Part {
    /// All of a `--tracks` file (trained on by a Section 5 spec with `--test-tracks`).
    Whole,
    /// The first part of a `--tracks` file split in time.
    Train,
    /// The rest of a split `--tracks` file, or all of a `--test-tracks` file.
    Test,
}

/// The tracks files to import and how.
pub struct TrackFiles<'a> {
    /// `--tracks`: one intersection file each, or a train/test pair with `split`.
    pub tracks: &'a [PathBuf],
    /// `--test-tracks`: one intersection file each, whole, for testing.
    pub test: &'a [PathBuf],
    /// The train fraction of a split in time.
    pub split: Option<f64>,
    /// Write tracks that sit far off the map (`--force`).
    pub force: bool,
}

/// Derives and writes `out/<tracks stem>.yaml` for each scene (see `scenes`). With
/// `split` (the train fraction), two files per tracks file instead:
/// `<stem>-train.yaml` on the first part of its time and `<stem>-test.yaml`
/// on the rest (`window`; a vehicle present at the boundary appears in
/// both). Every file is written under a temporary name, read back through
/// the recording checks and checked to hold one episode; only when all pass
/// are they renamed into place, so a failure leaves nothing behind.
pub fn write(
    map_path: &Path,
    m: &LaneMap,
    c: &Candidate,
    files: &TrackFiles,
    out: &Path,
) -> Result<Vec<Imported>, ImportError> {
    let mut stems = std::collections::BTreeSet::new();
    for scene in scenes(files.tracks).into_iter().chain(scenes(files.test)) {
        let stem = scene[0]
            .file_stem()
            .map_or_else(|| "tracks".into(), |s| s.to_string_lossy().into_owned());
        if !stems.insert(stem.clone()) {
            return Err(ImportError::SameName(stem));
        }
    }
    let created = !out.exists();
    std::fs::create_dir_all(out).map_err(|source| ImportError::Write {
        path: out.to_owned(),
        source,
    })?;
    let mut pending: Vec<(PathBuf, PathBuf)> = Vec::new();
    let result = write_all(map_path, m, c, files, out, &mut pending);
    match result {
        Ok(done) => {
            for (tmp, path) in &pending {
                std::fs::rename(tmp, path).map_err(|source| ImportError::Write {
                    path: path.clone(),
                    source,
                })?;
            }
            Ok(done
                .into_iter()
                .map(|mut d| {
                    d.yaml = pending
                        .iter()
                        .find(|(tmp, _)| *tmp == d.yaml)
                        .map_or(d.yaml.clone(), |(_, p)| p.clone());
                    d
                })
                .collect())
        }
        Err(e) => {
            for (tmp, _) in &pending {
                let _ = std::fs::remove_file(tmp);
            }
            if created {
                let _ = std::fs::remove_dir(out);
            }
            Err(e)
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn write_all(
    map_path: &Path,
    m: &LaneMap,
    c: &Candidate,
    files: &TrackFiles,
    out: &Path,
    pending: &mut Vec<(PathBuf, PathBuf)>,
) -> Result<Vec<Imported>, ImportError> {
    let params = SimParams::default();
    let clear_margin = params.clear_margin;
    let force = files.force;
    let mut done = Vec::new();
    let given = scenes(files.tracks)
        .into_iter()
        .map(|s| (s, files.split))
        .chain(scenes(files.test).into_iter().map(|s| (s, None)));
    let n_train = scenes(files.tracks).len();
    for (k, (scene, split)) in given.enumerate() {
        let for_test = k >= n_train;
        let t = &scene[0];
        let (points, extent, [t0, t1]) = track_points(&scene)?;
        let fit = m.fit(&points);
        if let Some((median, p90)) = fit.filter(|(median, _)| *median > FIT_ERROR_M && !force) {
            return Err(ImportError::OffMap {
                tracks: t.clone(),
                map: map_path.to_owned(),
                median,
                p90,
            });
        }
        let names: Vec<String> = scene
            .iter()
            .map(|t| {
                t.file_name().map_or_else(
                    || t.display().to_string(),
                    |n| n.to_string_lossy().into_owned(),
                )
            })
            .collect();
        let repaired = if m.repairs.is_empty() {
            String::new()
        } else {
            format!(
                "; the map repaired before lanelet2 read it: {}",
                m.repairs
                    .iter()
                    .map(|r| r.trim_start_matches("repaired: "))
                    .collect::<Vec<_>>()
                    .join("; ")
            )
        };
        let source = format!(
            "INTERACTION map {} with the tracks {}: {} from approach lanelet {} ({}), imported by `xfer import interaction`; outcomes from geometry (no labels){repaired}",
            map_path.file_name().map_or_else(|| map_path.display().to_string(), |n| n.to_string_lossy().into_owned()),
            names.join(" and "),
            c.turn.name(),
            c.approach,
            c.control
        );
        let derived = m
            .derive(
                c,
                &scene
                    .iter()
                    .map(|t| relative_to(t, out))
                    .collect::<Vec<_>>(),
                Some(&extent),
                clear_margin,
                source,
            )
            .map_err(|source| ImportError::Derive {
                map: map_path.to_owned(),
                source,
            })?;
        let stem = t
            .file_stem()
            .map_or_else(|| "tracks".into(), |s| s.to_string_lossy().into_owned());
        let header = format!(
            "# Imported from the lanelet2 map {} by `xfer import interaction --approach {}`.\n# Re-run the import rather than editing: every value is derived from the map.\n",
            map_path.display(),
            c.id
        );
        let parts: Vec<(String, Option<[u64; 2]>, Part)> = match split {
            None => vec![(
                stem.clone(),
                None,
                if for_test { Part::Test } else { Part::Whole },
            )],
            Some(f) => {
                let mid = t0 + ((t1 - t0) as f64 * f).round() as u64;
                vec![
                    (format!("{stem}-train"), Some([t0, mid]), Part::Train),
                    (format!("{stem}-test"), Some([mid, t1]), Part::Test),
                ]
            }
        };
        for (name, window, part_of) in parts {
            let mut part = derived.clone();
            part.file.window = window;
            let (yaml, tmp) = (
                out.join(format!("{name}.yaml")),
                out.join(format!(".{name}.yaml.tmp")),
            );
            std::fs::write(&tmp, format!("{header}{}", part.file.to_yaml())).map_err(|source| {
                ImportError::Write {
                    path: tmp.clone(),
                    source,
                }
            })?;
            pending.push((tmp.clone(), yaml));
            let recording = Recording::load(&tmp).map_err(ImportError::Check)?;
            recording
                .fits(&params)
                .map_err(|e| ImportError::Short(format!("{name}.yaml: {e}")))?;
            done.push(Imported {
                yaml: tmp,
                fit,
                derived: part,
                coverage: coverage::coverage(&recording, params.lane_width),
                recording,
                files: scene.clone(),
                part: part_of,
            });
        }
    }
    Ok(done)
}
