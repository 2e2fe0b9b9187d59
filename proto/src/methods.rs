//! The methods a run can train with, by name: the paper's baselines, L-SA and the rows of its
//! ablation (Table 2). What each one means is the storage daemon's (its presets: a sampling
//! and a querying rule); the learner only needs to know whether SupCon is on.

/// Every method, in the order `--help` lists them.
pub const METHODS: [&str; 9] = [
    "lsa",
    "gdan",
    "a5c",
    "a3c",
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

/// Whether `method` trains SupCon (every method but plain A3C).
pub fn uses_supcon(method: &str) -> bool {
    method != "a3c"
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_unknown_method_is_refused_naming_the_known_ones() {
        assert_eq!(check_method("gdan"), Ok("gdan"));
        let e = check_method("best").unwrap_err();
        assert!(
            e.starts_with("unknown method `best` (known: lsa, gdan, a5c, a3c,"),
            "{e}"
        );
        assert!(!uses_supcon("a3c") && uses_supcon("lsa"));
    }
}
