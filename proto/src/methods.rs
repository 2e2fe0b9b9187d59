//! The methods a run can train with, by name: the paper's baselines, L-SA and the rows of its
//! ablation (Table 2), and A3C + NGU. What each one means for the goal storage is the storage
//! daemon's (its presets: a sampling and a querying rule); the learner needs to know whether
//! SupCon is on, the learner and the actors whether NGU's intrinsic reward is.

/// Every method, in the order `--help` lists them.
pub const METHODS: [&str; 10] = [
    "lsa",
    "gdan",
    "a5c",
    "a3c",
    "ngu",
    "uniform-sampling",
    "a5c-sampling",
    "adaptive-sampling",
    "a5c-querying",
    "active-querying",
];

/// `name` if it is a method, else a one-line error listing them.
pub fn check_method(name: &str) -> Result<&str, String> {
    if METHODS.contains(&name) {
        Ok(name)
    } else {
        Err(format!(
            "unknown method `{name}` (known: {})",
            METHODS.join(", ")
        ))
    }
}

/// Whether `method` trains SupCon (every method but A3C and A3C + NGU).
pub fn uses_supcon(method: &str) -> bool {
    !matches!(method, "a3c" | "ngu")
}

/// Whether `method` trains on NGU's intrinsic reward (A3C + NGU).
pub fn uses_ngu(method: &str) -> bool {
    method == "ngu"
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_unknown_method_is_refused_naming_the_known_ones() {
        assert_eq!(check_method("gdan"), Ok("gdan"));
        let e = check_method("best").unwrap_err();
        assert!(
            e.starts_with("unknown method `best` (known: lsa, gdan, a5c, a3c, ngu,"),
            "{e}"
        );
        assert!(!uses_supcon("a3c") && !uses_supcon("ngu") && uses_supcon("lsa"));
        assert!(uses_ngu("ngu") && !uses_ngu("a3c") && !uses_ngu("lsa"));
    }
}
