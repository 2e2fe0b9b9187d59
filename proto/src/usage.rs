//! How every binary of the project reports a bad command line: one line on stderr, naming the
//! problem and pointing at `--help` (run.sh and the tests rely on it being one line); and how
//! it prints a report to a pipe that may close early.

use std::io::Write;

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
