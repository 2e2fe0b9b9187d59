//! How every binary of the project reports a bad command line: one line on stderr, naming the
//! problem and pointing at `--help` (run.sh and the tests rely on it being one line); and how
//! it prints a report to a pipe that may close early.

use std::io::Write;
use std::time::{Duration, Instant};

/// Says the first refusal of a kind at once, then at most one line per 10 s with the count
/// of those not said, so a stream of bad messages cannot flood a log.
#[derive(Debug)]
pub struct Throttled {
    what: &'static str,
    last: Option<Instant>,
    suppressed: u64,
}

impl Throttled {
    /// For refusals of `what` (`rollout`, `goal state`, …).
    pub fn new(what: &'static str) -> Throttled {
        Throttled {
            what,
            last: None,
            suppressed: 0,
        }
    }

    /// The line to log for a refusal because of `why`, when one is due.
    pub fn line(&mut self, why: &str) -> Option<String> {
        if self
            .last
            .is_some_and(|t| t.elapsed() < Duration::from_secs(10))
        {
            self.suppressed += 1;
            return None;
        }
        let more = match self.suppressed {
            0 => String::new(),
            n => format!(" ({n} more since the last warning)"),
        };
        self.last = Some(Instant::now());
        self.suppressed = 0;
        Some(format!("refused a {}: {why}{more}", self.what))
    }
}

/// The refusals of one channel's messages, each cause throttled on its own: another build
/// (protocol version), another run on the same prefix, or bad content. So a stream of one
/// kind cannot hide the first line of another.
#[derive(Debug)]
pub struct Refusals {
    version: Throttled,
    run: Throttled,
    content: Throttled,
}

impl Refusals {
    /// For messages of `what` (`rollout`, `goal state`, …).
    pub fn new(what: &'static str) -> Refusals {
        Refusals {
            version: Throttled::new(what),
            run: Throttled::new(what),
            content: Throttled::new(what),
        }
    }

    /// The line to log for a message that failed its protocol check, when one is due.
    pub fn protocol(&mut self, e: &crate::ProtoError) -> Option<String> {
        match e {
            crate::ProtoError::OtherRun { .. } => self.run.line(&e.to_string()),
            _ => self.version.line(&e.to_string()),
        }
    }

    /// The line to log for a message refused for its content, when one is due.
    pub fn content(&mut self, why: &str) -> Option<String> {
        self.content.line(why)
    }
}

/// The run id as the processes take it on their command lines: 16 hex digits (`0` for
/// processes started by hand, outside a supervised run).
pub fn parse_run_id(text: &str) -> Result<u64, String> {
    if text.is_empty() || text.len() > 16 {
        return Err(format!("a run id is 1 to 16 hex digits, not `{text}`"));
    }
    u64::from_str_radix(text, 16)
        .map_err(|_| format!("a run id is 1 to 16 hex digits, not `{text}`"))
}

/// The first paragraph of a command-line parser's error text, joined into one line, as
/// `<program>: <message> (see `<program> --help`)`.
pub fn one_line(program: &str, error_text: &str) -> String {
    let first: Vec<&str> = error_text
        .lines()
        .take_while(|l| !l.trim().is_empty())
        .map(str::trim)
        .collect();
    let message = first.join(" ");
    format!(
        "{program}: {} (see `{program} --help`)",
        message.trim_start_matches("error: ")
    )
}

/// Writes `text` to stdout. A reader that closed the pipe early (`| head`) has seen what it
/// wanted: that is not an error; every other write error is.
pub fn print_report(text: &str) -> std::io::Result<()> {
    let mut stdout = std::io::stdout().lock();
    match stdout
        .write_all(text.as_bytes())
        .and_then(|()| stdout.flush())
    {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        other => other,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refusals_are_said_once_then_counted() {
        let mut t = Throttled::new("rollout");
        assert_eq!(t.line("bad").as_deref(), Some("refused a rollout: bad"));
        assert_eq!(t.line("bad"), None);
        assert_eq!(t.line("bad"), None);
        assert_eq!(t.suppressed, 2);
    }

    #[test]
    fn each_cause_of_refusal_is_said_on_its_own() {
        let mut r = Refusals::new("goal state");
        let version = crate::ProtoError::VersionMismatch {
            channel: "goal-state",
            expected: 2,
            found: 3,
        };
        let run = crate::ProtoError::OtherRun {
            channel: "goal-state",
            expected: 1,
            found: 2,
        };
        assert!(r.protocol(&version).is_some());
        assert!(r.protocol(&version).is_none());
        assert!(
            r.protocol(&run)
                .unwrap()
                .contains("another run uses this prefix")
        );
        assert!(r.content("label 9 of 4 targets").is_some());
    }

    #[test]
    fn run_ids_read_as_hex() {
        assert_eq!(parse_run_id("0"), Ok(0));
        assert_eq!(parse_run_id("f7c4d5d0f1be156f"), Ok(0xf7c4_d5d0_f1be_156f));
        assert!(parse_run_id("xyz").is_err() && parse_run_id("12345678901234567").is_err());
    }

    #[test]
    fn the_first_paragraph_becomes_one_line() {
        let text = "error: invalid value 'x' for '--capacity <CAPACITY>':\n  invalid digit\n\n\
                    Usage: storage-daemon run --capacity <CAPACITY>\n\nFor more information, try '--help'.\n";
        assert_eq!(
            one_line("storage-daemon", text),
            "storage-daemon: invalid value 'x' for '--capacity <CAPACITY>': invalid digit \
             (see `storage-daemon --help`)"
        );
    }
}
