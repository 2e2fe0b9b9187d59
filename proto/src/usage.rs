//! How every binary of the project reports a bad command line: one line on stderr, naming the
//! problem and pointing at `--help` (run.sh and the tests rely on it being one line).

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
