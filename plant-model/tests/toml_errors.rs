//! A TOML spec's parse error echoes at most `EXCERPT_CHARS` characters of the offending
//! line, around the column of the error (`toml` echoes the whole line, and the line of a
//! spec from a request may be megabytes long); short lines read as `toml` renders them.

use plant_model::error::{EXCERPT_CHARS, MESSAGE_CHARS};
use plant_model::{ProblemSpec, RawSpec, SpecError};

const HEAD: &str = "name = \"t\"\ndt = 0.05\nQ = [[1.0]]\nR = [[1.0]]\n";

fn parse_error(text: &str) -> String {
    match ProblemSpec::from_toml(text) {
        Err(SpecError::Parse(message)) => message,
        Err(e) => panic!("not a parse error: {e}"),
        Ok(_) => panic!("accepted"),
    }
}

/// The lines of `message`: the header, the gutter, the excerpt and the carets.
fn excerpt_and_carets(message: &str) -> (String, String) {
    let lines: Vec<&str> = message.lines().collect();
    let strip = |l: &str| {
        l.split_once(" | ")
            .map_or(String::new(), |(_, r)| r.to_owned())
    };
    (strip(lines[2]), strip(lines[3]))
}

#[test]
fn short_lines_read_as_toml_renders_them() {
    for text in [
        format!("{HEAD}A = [[1.0]] @\n"),
        format!("{HEAD}B = [[1.0]\n"),
        "name = \"t\"\ndt = \"fast\"\nQ = [[1.0]]\nR = [[1.0]]\n".to_owned(),
    ] {
        let ours = parse_error(&text);
        let theirs = toml::from_str::<RawSpec>(&text).unwrap_err().to_string();
        assert_eq!(ours, theirs.trim_end(), "{text}");
        assert!(ours.starts_with("TOML parse error at line "), "{ours}");
    }
}

#[test]
fn a_long_line_is_cut_around_the_error() {
    // The error (the `@`) 100 000 characters into a 200 000-character line.
    let long = "x".repeat(100_000);
    let text = format!("{HEAD}description = \"{long}\" @ \"{long}\"\n");
    let message = parse_error(&text);
    let column = "description = \"".len() + long.len() + 3;
    assert!(
        message.starts_with(&format!("TOML parse error at line 5, column {column}\n")),
        "{}",
        &message[..200.min(message.len())]
    );
    assert!(
        message.len() < 2 * EXCERPT_CHARS + MESSAGE_CHARS + 200,
        "{} bytes",
        message.len()
    );
    let (excerpt, carets) = excerpt_and_carets(&message);
    assert_eq!(excerpt.chars().count(), EXCERPT_CHARS + 2, "{excerpt}");
    assert!(
        excerpt.starts_with('…') && excerpt.ends_with('…'),
        "{excerpt}"
    );
    // The caret stands under the `@`.
    let at = carets.find('^').expect("a caret");
    assert_eq!(excerpt.chars().nth(at), Some('@'), "{excerpt}\n{carets}");
    assert_eq!(carets.trim(), "^");
}

#[test]
fn a_long_line_is_cut_at_its_ends_when_the_error_is_near_them() {
    // Near the start: no `…` before.
    let text = format!("{HEAD}A = @{}\n", "x".repeat(50_000));
    let (excerpt, carets) = excerpt_and_carets(&parse_error(&text));
    assert!(
        excerpt.starts_with("A = @") && excerpt.ends_with('…'),
        "{excerpt}"
    );
    assert_eq!(excerpt.chars().count(), EXCERPT_CHARS + 1);
    assert_eq!(carets.find('^'), Some(4), "{carets}");
    // Near the end: no `…` after.
    let text = format!("{HEAD}description = \"{}\" @\n", "x".repeat(50_000));
    let (excerpt, carets) = excerpt_and_carets(&parse_error(&text));
    assert!(
        excerpt.starts_with('…') && excerpt.ends_with("\" @"),
        "{excerpt}"
    );
    let at = carets.find('^').expect("a caret");
    assert_eq!(excerpt.chars().nth(at), Some('@'), "{excerpt}\n{carets}");
}

#[test]
fn a_long_value_in_the_message_is_cut_too() {
    // serde's message echoes the value (`invalid type: string "..."`), its span marks it.
    let text = format!(
        "name = \"t\"\ndt = \"{}\"\nQ = [[1.0]]\nR = [[1.0]]\n",
        "s".repeat(100_000)
    );
    let message = parse_error(&text);
    assert!(
        message.len() < 2 * EXCERPT_CHARS + MESSAGE_CHARS + 200,
        "{} bytes",
        message.len()
    );
    assert!(
        message.contains("invalid type: string") && message.ends_with('…'),
        "{message}"
    );
    // The carets mark the value up to the excerpt's end, not 100 000 of them.
    let (excerpt, carets) = excerpt_and_carets(&message);
    assert!(carets.trim().chars().all(|c| c == '^'));
    assert!(carets.len() <= excerpt.chars().count() + 1, "{carets}");
}
