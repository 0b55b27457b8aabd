//! The fixed policies an `evaluate` stage can name instead of a model
//! (`policy: go` or `policy: ttc`): the yardsticks a learned net is read
//! against. They play the same episodes, from the same evaluation seed, as
//! a model evaluation does; the engine's `xfer_sim::policy` plays them.

/// A baseline policy.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Baseline {
    /// Go at the first decision, whatever the traffic.
    Go,
    /// Go when every car's time-to-collision margin exceeds the default threshold.
    Ttc,
}

impl Baseline {
    pub const ALL: [Baseline; 2] = [Baseline::Go, Baseline::Ttc];

    /// The name in a spec, the job's key and the store.
    pub fn name(self) -> &'static str {
        match self {
            Baseline::Go => "go",
            Baseline::Ttc => "ttc",
        }
    }

    /// How the report says it.
    pub fn label(self) -> &'static str {
        match self {
            Baseline::Go => "blind go",
            Baseline::Ttc => "TTC",
        }
    }

    pub fn parse(s: &str) -> Option<Baseline> {
        Baseline::ALL.into_iter().find(|b| b.name() == s)
    }
}

impl std::fmt::Display for Baseline {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl serde::Serialize for Baseline {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

impl<'de> serde::Deserialize<'de> for Baseline {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        Baseline::parse(&s).ok_or_else(|| serde::de::Error::custom(format!("no baseline `{s}`")))
    }
}
