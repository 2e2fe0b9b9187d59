//! The learner's gradient settings by name, as `learner run` and `deploy/run.sh` take them:
//! what a step is taken with (`--gradients`), its clip (`--max-grad-norm`) and AMSGrad's
//! epsilon (`--adam-eps`). One parser for both, so the supervisor refuses what the learner
//! would.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

/// What each optimizer step is taken with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Gradients {
    /// The episode's own gradient (SPEC §4), clipped on its own if a clip is set.
    Plain,
    /// The authors' code: the gradient added to one of 20 running sums that are never zeroed,
    /// the sum clipped in place and stepped with.
    Authors,
}

impl Gradients {
    /// The clip a run of these gradients takes when `--max-grad-norm` is not given: none for
    /// plain gradients (see docs/learning-check), the authors' 10 for theirs.
    pub fn default_max_grad_norm(self) -> &'static str {
        match self {
            Gradients::Plain => "off",
            Gradients::Authors => "10",
        }
    }
}

impl FromStr for Gradients {
    type Err = String;

    fn from_str(text: &str) -> Result<Gradients, String> {
        match text {
            "plain" => Ok(Gradients::Plain),
            "authors" => Ok(Gradients::Authors),
            _ => Err(format!(
                "--gradients takes `plain` or `authors`, not `{text}`"
            )),
        }
    }
}

impl fmt::Display for Gradients {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Gradients::Plain => "plain",
            Gradients::Authors => "authors",
        })
    }
}

/// The authors' Adam epsilon (`shared_optim.py` of their GDAN code), the default since the
/// learning check of `docs/learning-check/README.md` section 6: GDAN on `studio`, two seeds,
/// learned faster with it than with PyTorch's.
pub const DEFAULT_ADAM_EPS: f64 = 1e-3;
/// PyTorch's, which SPEC §4 keeps: what every run recorded before `--adam-eps` trained with.
pub const PYTORCH_ADAM_EPS: f64 = 1e-8;

/// `--max-grad-norm`: `off` (no clip), or a positive finite number.
pub fn parse_max_grad_norm(text: &str) -> Result<Option<f64>, String> {
    if text == "off" {
        return Ok(None);
    }
    match text.parse::<f64>() {
        Ok(norm) if norm.is_finite() && norm > 0.0 => Ok(Some(norm)),
        _ => Err(format!(
            "--max-grad-norm takes a positive number or `off`, not `{text}`"
        )),
    }
}

/// `--adam-eps`: a positive finite number below 1.
pub fn parse_adam_eps(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(eps) if eps.is_finite() && eps > 0.0 && eps < 1.0 => Ok(eps),
        _ => Err(format!(
            "--adam-eps takes a positive number below 1 (such as 1e-8 or 1e-3), not `{text}`"
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_setting_parses_what_it_names_and_refuses_the_rest_in_one_line() {
        assert_eq!("authors".parse(), Ok(Gradients::Authors));
        assert_eq!("plain".parse::<Gradients>().unwrap().to_string(), "plain");
        assert_eq!(
            "author".parse::<Gradients>().unwrap_err(),
            "--gradients takes `plain` or `authors`, not `author`"
        );
        assert_eq!(Gradients::Authors.default_max_grad_norm(), "10");
        assert_eq!(Gradients::Plain.default_max_grad_norm(), "off");
        assert_eq!(parse_max_grad_norm("off"), Ok(None));
        assert_eq!(parse_max_grad_norm("10"), Ok(Some(10.0)));
        for bad in ["0", "-1", "inf", "ten"] {
            assert!(parse_max_grad_norm(bad).unwrap_err().contains(bad));
        }
        assert_eq!(parse_adam_eps("1e-3"), Ok(0.001));
        for bad in ["0", "1", "nan", "-1e-3", "small"] {
            assert!(parse_adam_eps(bad).unwrap_err().contains(bad), "{bad}");
        }
    }
}
