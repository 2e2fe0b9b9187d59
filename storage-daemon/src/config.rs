//! What the daemon is configured with: the method (a sampling rule and a querying rule) and the
//! numbers of SPEC §5, checked before anything starts.

use std::fmt;
use std::str::FromStr;

use proto::MapName;
use serde::{Deserialize, Serialize};

/// How a SupCon batch is split between targets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Sampling {
    /// No SupCon batches (plain A3C): requests get empty batches.
    None,
    /// In proportion to what is stored (a uniform draw from the storage): GDAN.
    Random,
    /// The same number of stacks for every target.
    Uniform,
    /// A5C's score-based distribution over the success rates.
    A5c,
    /// L-SA's adaptive sampling: `m` of the batch to the focused target.
    Adaptive,
}

/// How each training episode's instruction is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Querying {
    /// Uniformly at random: GDAN, A3C.
    Random,
    /// A5C's score-based distribution over the success rates.
    A5c,
    /// L-SA's active querying, softmax of 1 / (storage share · τa).
    Active,
}

const SAMPLING_NAMES: [(&str, Sampling); 5] = [
    ("none", Sampling::None),
    ("random", Sampling::Random),
    ("uniform", Sampling::Uniform),
    ("a5c", Sampling::A5c),
    ("adaptive", Sampling::Adaptive),
];

const QUERYING_NAMES: [(&str, Querying); 3] = [
    ("random", Querying::Random),
    ("a5c", Querying::A5c),
    ("active", Querying::Active),
];

/// The named methods: the paper's baselines, L-SA, and the rows of its ablation (Table 2),
/// which are GDAN with one of its two rules replaced. For the daemon A3C + NGU is A3C: its
/// bonus lives in the actors and the learner.
pub const PRESETS: [(&str, Sampling, Querying); 10] = [
    ("lsa", Sampling::Adaptive, Querying::Active),
    ("gdan", Sampling::Random, Querying::Random),
    ("a5c", Sampling::A5c, Querying::A5c),
    ("a3c", Sampling::None, Querying::Random),
    ("ngu", Sampling::None, Querying::Random),
    ("uniform-sampling", Sampling::Uniform, Querying::Random),
    ("a5c-sampling", Sampling::A5c, Querying::Random),
    ("adaptive-sampling", Sampling::Adaptive, Querying::Random),
    ("a5c-querying", Sampling::Random, Querying::A5c),
    ("active-querying", Sampling::Random, Querying::Active),
];

fn names<T>(table: &[(&str, T)]) -> String {
    table.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", ")
}

impl FromStr for Sampling {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        SAMPLING_NAMES
            .iter()
            .find(|(n, _)| *n == s)
            .map(|(_, v)| *v)
            .ok_or_else(|| {
                format!(
                    "unknown sampling rule `{s}` (known: {})",
                    names(&SAMPLING_NAMES)
                )
            })
    }
}

impl FromStr for Querying {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        QUERYING_NAMES
            .iter()
            .find(|(n, _)| *n == s)
            .map(|(_, v)| *v)
            .ok_or_else(|| {
                format!(
                    "unknown querying rule `{s}` (known: {})",
                    names(&QUERYING_NAMES)
                )
            })
    }
}

impl fmt::Display for Sampling {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let name = SAMPLING_NAMES.iter().find(|(_, v)| v == self).unwrap().0;
        f.write_str(name)
    }
}

impl fmt::Display for Querying {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let name = QUERYING_NAMES.iter().find(|(_, v)| v == self).unwrap().0;
        f.write_str(name)
    }
}

/// The rules of a named method.
pub fn preset(name: &str) -> Result<(Sampling, Querying), String> {
    PRESETS
        .iter()
        .find(|(n, _, _)| *n == name)
        .map(|(_, s, q)| (*s, *q))
        .ok_or_else(|| {
            let known = PRESETS.iter().map(|p| p.0).collect::<Vec<_>>().join(", ");
            format!("unknown method `{name}` (known: {known})")
        })
}

fn default_compression_level() -> i32 {
    proto::packed::DEFAULT_LEVEL
}

/// The daemon's resolved configuration, as written to `storage-daemon.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DaemonConfig {
    /// The map, which fixes the targets.
    pub map: MapName,
    /// The method's name (a preset, or `custom` when a rule was overridden).
    pub method: String,
    /// Sampling rule.
    pub sampling: Sampling,
    /// Querying rule.
    pub querying: Querying,
    /// Stacks the goal storage holds (SPEC: 100,000).
    pub capacity: usize,
    /// Goal states stored before learning starts (SPEC: 1,000).
    pub warmup: usize,
    /// Episodes in each success-rate window `W` (SPEC: 100).
    pub window: usize,
    /// Share of the batch that goes to the focused target, `m` (SPEC: 0.7).
    pub focus_share: f64,
    /// Learner updates between two focus decisions (SPEC: 50).
    pub focus_interval: u64,
    /// Temperature of active querying, `τa` (SPEC: 60).
    pub tau_a: f64,
    /// Seconds between storage snapshots.
    pub snapshot_secs: f64,
    /// The zstd level goal states are packed at (`proto::packed`); a run written before the
    /// storage was packed reads as the default.
    #[serde(default = "default_compression_level")]
    pub compression_level: i32,
    /// Seconds between two rows of `storage.csv`.
    pub report_secs: f64,
    /// Seed of the sampler.
    pub seed: u64,
}

impl DaemonConfig {
    /// SPEC §5's defaults for `map` and `method`.
    pub fn new(map: MapName, method: &str) -> Result<DaemonConfig, String> {
        let (sampling, querying) = preset(method)?;
        Ok(DaemonConfig {
            map,
            method: method.to_string(),
            sampling,
            querying,
            capacity: 100_000,
            warmup: 1_000,
            window: 100,
            focus_share: 0.7,
            focus_interval: 50,
            tau_a: 60.0,
            snapshot_secs: 60.0,
            compression_level: proto::packed::DEFAULT_LEVEL,
            report_secs: 10.0,
            seed: 1,
        })
    }

    /// Every value in range, or one line naming the first one that is not.
    pub fn validate(&self) -> Result<(), String> {
        if self.capacity == 0 {
            return Err("capacity must be at least 1 (got 0)".into());
        }
        if self.capacity > 1 << 24 {
            return Err(format!(
                "capacity {} is above the limit of {} stacks",
                self.capacity,
                1 << 24
            ));
        }
        if self.warmup > self.capacity {
            return Err(format!(
                "warm-up of {} goal states is more than the capacity {}",
                self.warmup, self.capacity
            ));
        }
        if self.window == 0 {
            return Err("the success window must hold at least 1 episode (got 0)".into());
        }
        if !(0.0..=1.0).contains(&self.focus_share) {
            return Err(format!(
                "m (focus share) must be in [0, 1] (got {})",
                self.focus_share
            ));
        }
        if self.focus_interval == 0 {
            return Err("the focus interval must be at least 1 update (got 0)".into());
        }
        if !(self.tau_a > 0.0 && self.tau_a.is_finite()) {
            return Err(format!("τa (tau-a) must be positive (got {})", self.tau_a));
        }
        proto::packed::check_level(self.compression_level)?;
        for (name, v) in [
            ("snapshot interval", self.snapshot_secs),
            ("report interval", self.report_secs),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return Err(format!("the {name} must be positive seconds (got {v})"));
            }
        }
        Ok(())
    }

    /// Targets on the map.
    pub fn targets(&self) -> usize {
        self.map.targets().len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_name_the_papers_rules() {
        assert_eq!(preset("lsa"), Ok((Sampling::Adaptive, Querying::Active)));
        assert_eq!(preset("gdan"), Ok((Sampling::Random, Querying::Random)));
        assert_eq!(preset("a5c"), Ok((Sampling::A5c, Querying::A5c)));
        assert_eq!(
            preset("active-querying"),
            Ok((Sampling::Random, Querying::Active))
        );
        let err = preset("lsaa").unwrap_err();
        assert!(err.contains("`lsaa`") && err.contains("gdan"), "{err}");
    }

    #[test]
    fn every_method_of_the_contract_has_a_preset_and_no_other() {
        let names: Vec<&str> = PRESETS.iter().map(|p| p.0).collect();
        assert_eq!(names, proto::methods::METHODS);
    }

    #[test]
    fn rule_names_round_trip_and_unknown_ones_are_named() {
        for (name, s) in SAMPLING_NAMES {
            assert_eq!(name.parse::<Sampling>(), Ok(s));
            assert_eq!(s.to_string(), name);
        }
        for (name, q) in QUERYING_NAMES {
            assert_eq!(name.parse::<Querying>(), Ok(q));
        }
        assert!("activ".parse::<Querying>().unwrap_err().contains("`activ`"));
    }

    #[test]
    fn bad_values_are_one_line_naming_the_value() {
        let good = DaemonConfig::new(MapName::Studio2N2H, "lsa").unwrap();
        assert_eq!(good.validate(), Ok(()));
        type Change = fn(&mut DaemonConfig);
        let cases: [(&str, Change); 7] = [
            ("compression level 40", |c| c.compression_level = 40),
            ("capacity", |c| c.capacity = 0),
            ("m (focus share)", |c| c.focus_share = 1.5),
            ("τa", |c| c.tau_a = 0.0),
            ("τa", |c| c.tau_a = -3.0),
            ("warm-up", |c| c.warmup = c.capacity + 1),
            ("window", |c| c.window = 0),
        ];
        for (what, change) in cases {
            let mut c = good.clone();
            change(&mut c);
            let err = c.validate().unwrap_err();
            assert!(err.contains(what) && !err.contains('\n'), "{err}");
        }
    }

    #[test]
    fn the_json_refuses_unknown_keys() {
        let c = DaemonConfig::new(MapName::Studio2N2H, "gdan").unwrap();
        let json = serde_json::to_string(&c).unwrap();
        assert_eq!(serde_json::from_str::<DaemonConfig>(&json).unwrap(), c);
        // A run from before the storage was packed has no level: it reads as the default.
        let old = json.replacen("\"compression_level\":3,", "", 1);
        assert_ne!(old, json);
        assert_eq!(serde_json::from_str::<DaemonConfig>(&old).unwrap(), c);
        let bad = json.replacen("\"window\"", "\"windw\"", 1);
        let err = serde_json::from_str::<DaemonConfig>(&bad).unwrap_err();
        assert!(err.to_string().contains("windw"), "{err}");
    }
}
