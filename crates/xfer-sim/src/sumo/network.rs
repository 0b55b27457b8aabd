//! The scenario files: plain nodes/edges/connections XML generated from the
//! parameters, built into a SUMO network by the `netconvert` that ships in the
//! eclipse-sumo wheel, and cached by content hash. Also the routes file with
//! the vehicle types.
//!
//! Layout (SUMO coordinates, metres): the junction `C` is at the origin. The
//! crossing road runs west–east along y = 0, `lanes` lanes each way: edges
//! `we_in`/`we_out` carry eastbound traffic (south half, the ego's near side),
//! `ew_in`/`ew_out` westbound (north half). The ego comes from the south on
//! `s_in` and leaves on `we_out` (right), `ew_out` (left, into the inner lane)
//! or `sn_out` (forward). Lane 0 is the outer lane of an edge.
use std::path::{Path, PathBuf};
use std::process::Command;

use super::python::site_packages;
use crate::params::SimParams;

/// Length of the ego's approach and exit arms, m.
pub const EGO_ARM_LENGTH: f64 = 50.0;

/// Errors while building the network.
#[derive(Debug, thiserror::Error)]
pub enum NetworkError {
    #[error("cannot run netconvert at {path}: {source}\n  (hint: the eclipse-sumo wheel ships it; run ./test.sh or ./xfer to install .venv)")]
    Spawn {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("netconvert failed on {dir}:\n{stderr}")]
    Failed { dir: PathBuf, stderr: String },
    #[error("cannot write scenario files in {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// Built scenario files for one lane count and parameter set.
#[derive(Clone, Debug)]
pub struct Network {
    /// The `.net.xml` built by netconvert.
    pub net_file: PathBuf,
    /// The routes file with vehicle types and routes.
    pub routes_file: PathBuf,
    /// Lanes each way on the crossing road.
    pub lanes: u32,
}

/// The SUMO home inside the eclipse-sumo wheel.
pub fn sumo_home() -> PathBuf {
    site_packages().join("sumo")
}

/// Lane-change permission of the lanes only traffic drives on (the crossing
/// road up to and through the junction): no change to the right (only class
/// `custom1`, which no vehicle here has, may; netconvert drops `ignoring`
/// and refuses an empty list).
///
/// Traffic never wants to change lanes (no strategic changes, no speed-gain,
/// keep-right or cooperative incentive), but on a multi-lane edge SUMO's
/// LC2013 model still evaluates every car's wish in both directions on every
/// step: a quarter of a step on `challenge`. The evaluation towards the
/// left has an effect without any change: a car does not overtake a slower
/// one on its left (it adapts its speed), so it must stay. The evaluation
/// towards the right has none here; prohibiting that direction skips it, and
/// the simulation stays bit-identical (the trace digest of `benches/sim.rs`).
/// The exit lanes keep their permissions: the ego drives there, and its own
/// lane-change model is SUMO's default.
const NO_CHANGE_RIGHT: &str = r#"changeRight="custom1""#;

fn nodes_xml(p: &SimParams) -> String {
    let (l, x, a) = (p.road_length, p.exit_length, EGO_ARM_LENGTH);
    format!(
        r#"<nodes>
    <node id="C" x="0" y="0" type="priority"/>
    <node id="W" x="{}" y="0" type="dead_end"/>
    <node id="E" x="{l}" y="0" type="dead_end"/>
    <node id="Wx" x="{}" y="0" type="dead_end"/>
    <node id="Ex" x="{x}" y="0" type="dead_end"/>
    <node id="S" x="0" y="{}" type="dead_end"/>
    <node id="N" x="0" y="{a}" type="dead_end"/>
</nodes>
"#,
        -l, -x, -a
    )
}

fn edges_xml(p: &SimParams, lanes: u32) -> String {
    let v = p.speed_limit;
    let w = p.lane_width;
    let edge = |id: &str, from: &str, to: &str, n: u32, prio: u32, lane_attrs: &str| {
        let head = format!(
            r#"    <edge id="{id}" from="{from}" to="{to}" numLanes="{n}" speed="{v}" width="{w}" priority="{prio}""#
        );
        if n == 1 || lane_attrs.is_empty() {
            return format!("{head}/>");
        }
        let lanes: String = (0..n)
            .map(|i| format!("\n        <lane index=\"{i}\" {lane_attrs}/>"))
            .collect();
        format!("{head}>{lanes}\n    </edge>")
    };
    [
        "<edges>".to_owned(),
        edge("we_in", "W", "C", lanes, 3, NO_CHANGE_RIGHT),
        edge("we_out", "C", "Ex", lanes, 3, ""),
        edge("ew_in", "E", "C", lanes, 3, NO_CHANGE_RIGHT),
        edge("ew_out", "C", "Wx", lanes, 3, ""),
        edge("s_in", "S", "C", 1, 1, ""),
        edge("sn_out", "C", "N", 1, 1, ""),
        "</edges>\n".to_owned(),
    ]
    .join("\n")
}

fn connections_xml(lanes: u32) -> String {
    let mut out = vec!["<connections>".to_owned()];
    for i in 0..lanes {
        out.push(format!(r#"    <connection from="we_in" to="we_out" fromLane="{i}" toLane="{i}" {NO_CHANGE_RIGHT}/>"#));
        out.push(format!(r#"    <connection from="ew_in" to="ew_out" fromLane="{i}" toLane="{i}" {NO_CHANGE_RIGHT}/>"#));
    }
    out.push(r#"    <connection from="s_in" to="we_out" fromLane="0" toLane="0"/>"#.to_owned());
    out.push(r#"    <connection from="s_in" to="sn_out" fromLane="0" toLane="0"/>"#.to_owned());
    out.push(format!(
        r#"    <connection from="s_in" to="ew_out" fromLane="0" toLane="{}"/>"#,
        lanes - 1
    ));
    out.push("</connections>\n".to_owned());
    out.join("\n")
}

/// The routes file: traffic and ego vehicle types, and the routes they drive.
fn routes_xml(p: &SimParams) -> String {
    // jmIgnoreJunctionFoeProb=1 makes traffic ignore a foe already inside the
    // junction, i.e. it does not brake for the ego there.
    let ignore = if p.traffic_yields { 0.0 } else { 1.0 };
    format!(
        r#"<routes>
    <vType id="car" carFollowModel="IDM" sigma="{sigma}" tau="{tau}" speedDev="0" length="5" width="1.8"
           minGap="2.5" accel="2.6" decel="4.5" emergencyDecel="9" lcStrategic="-1" lcSpeedGain="0"
           lcKeepRight="0" lcCooperative="0" jmIgnoreJunctionFoeProb="{ignore}" jmIgnoreFoeProb="0"/>
    <vType id="ego" length="5" width="1.8" minGap="0" accel="{accel}" decel="4.5" sigma="0" speedDev="0"/>
    <route id="we" edges="we_in we_out"/>
    <route id="ew" edges="ew_in ew_out"/>
    <route id="we_tail" edges="we_out"/>
    <route id="ew_tail" edges="ew_out"/>
    <route id="ego_right" edges="s_in we_out"/>
    <route id="ego_left" edges="s_in ew_out"/>
    <route id="ego_forward" edges="s_in sn_out"/>
</routes>
"#,
        sigma = p.sigma,
        tau = p.headway,
        accel = p.ego_accel,
    )
}

fn hash_hex(text: &str) -> String {
    // FNV-1a, 64 bit, twice with different offsets: a cache key, not security.
    let fnv = |offset: u64| {
        text.bytes()
            .fold(offset, |h, b| (h ^ b as u64).wrapping_mul(0x100_0000_01b3))
    };
    format!(
        "{:016x}{:016x}",
        fnv(0xcbf2_9ce4_8422_2325),
        fnv(0x8422_2325_cbf2_9ce4)
    )
}

/// Where built networks are cached: `$XFER_CACHE/nets`, else `~/.cache/xfer/nets`.
fn cache_root() -> PathBuf {
    if let Some(dir) = std::env::var_os("XFER_CACHE") {
        return PathBuf::from(dir).join("nets");
    }
    match std::env::var_os("HOME") {
        Some(home) => PathBuf::from(home).join(".cache/xfer/nets"),
        None => std::env::temp_dir().join("xfer-nets"),
    }
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> NetworkError + '_ {
    move |source| NetworkError::Io {
        path: path.to_owned(),
        source,
    }
}

/// Builds (or finds in the cache) the network for `lanes` lanes each way.
pub fn build(p: &SimParams, lanes: u32) -> Result<Network, NetworkError> {
    let nodes = nodes_xml(p);
    let edges = edges_xml(p, lanes);
    let cons = connections_xml(lanes);
    let routes = routes_xml(p);
    let netconvert = sumo_home().join("bin/netconvert");
    // The version of SUMO is pinned by the environment, whose path is in the key.
    let key = hash_hex(&format!(
        "{nodes}{edges}{cons}{routes}{}",
        netconvert.display()
    ));
    let dir = cache_root().join(&key);
    let net = Network {
        net_file: dir.join("net.net.xml"),
        routes_file: dir.join("routes.rou.xml"),
        lanes,
    };
    if net.net_file.exists() && net.routes_file.exists() {
        return Ok(net);
    }
    let root = cache_root();
    std::fs::create_dir_all(&root).map_err(io_err(&root))?;
    let tmp = root.join(format!(".{key}.{}", std::process::id()));
    std::fs::create_dir_all(&tmp).map_err(io_err(&tmp))?;
    for (name, text) in [
        ("net.nod.xml", &nodes),
        ("net.edg.xml", &edges),
        ("net.con.xml", &cons),
        ("routes.rou.xml", &routes),
    ] {
        let path = tmp.join(name);
        std::fs::write(&path, text).map_err(io_err(&path))?;
    }
    let out = Command::new(&netconvert)
        .current_dir(&tmp)
        .env("SUMO_HOME", sumo_home())
        .args([
            "--node-files",
            "net.nod.xml",
            "--edge-files",
            "net.edg.xml",
            "--connection-files",
            "net.con.xml",
            "--output-file",
            "net.net.xml",
            "--no-turnarounds",
            "true",
            "--offset.disable-normalization",
            "true",
            "--junctions.corner-detail",
            "5",
            "--no-warnings",
            "true",
        ])
        .output()
        .map_err(|source| NetworkError::Spawn {
            path: netconvert.clone(),
            source,
        })?;
    if !out.status.success() {
        return Err(NetworkError::Failed {
            dir: tmp,
            stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
        });
    }
    // Publish atomically; a concurrent builder may have won the race, which is fine.
    if std::fs::rename(&tmp, &dir).is_err() {
        let _ = std::fs::remove_dir_all(&tmp);
    }
    if !net.net_file.exists() {
        return Err(NetworkError::Io {
            path: net.net_file.clone(),
            source: std::io::Error::new(
                std::io::ErrorKind::NotFound,
                "network missing after build",
            ),
        });
    }
    Ok(net)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn connections_cover_every_lane_and_the_ego_turns() {
        let x = connections_xml(3);
        assert_eq!(x.matches("from=\"we_in\"").count(), 3);
        assert!(x.contains(r#"from="s_in" to="ew_out" fromLane="0" toLane="2""#));
    }

    #[test]
    fn cache_key_depends_on_parameters() {
        let a = SimParams::default();
        let b = SimParams {
            sigma: 0.3,
            ..SimParams::default()
        };
        assert_ne!(hash_hex(&routes_xml(&a)), hash_hex(&routes_xml(&b)));
    }
}
