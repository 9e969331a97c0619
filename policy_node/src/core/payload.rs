//! Untrusted text in log lines, bounded: a peer can send a 1 MB string, and the node must not
//! write it whole to stderr and `/rosout`. [`Bounded`] shows a short text quoted as it is and a
//! long one as a prefix and its length: `"abc…" (1048576 bytes)`.

use std::fmt;

/// Bytes of a payload shown before it is cut.
pub const PREFIX_BYTES: usize = 64;

/// Longest log record (bytes) the logger writes; longer ones are cut the same way, as a last
/// line of defence for text that reached a message without passing through [`Bounded`].
pub const RECORD_BYTES: usize = 4096;

/// Displays `text` quoted and escaped (`{:?}`-like), cut to [`PREFIX_BYTES`] with its length.
#[derive(Debug, Clone, Copy)]
pub struct Bounded<'a>(pub &'a str);

impl fmt::Display for Bounded<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let s = self.0;
        if s.len() <= PREFIX_BYTES {
            write!(f, "\"{}\"", s.escape_debug())
        } else {
            let head = prefix(s, PREFIX_BYTES);
            write!(f, "\"{}…\" ({} bytes)", head.escape_debug(), s.len())
        }
    }
}

/// `text` unchanged when it fits in `max` bytes, else its first bytes (on a character
/// boundary) and its length.
pub fn cut(text: &str, max: usize) -> std::borrow::Cow<'_, str> {
    if text.len() <= max {
        text.into()
    } else {
        format!("{}… ({} bytes)", prefix(text, max), text.len()).into()
    }
}

/// The longest prefix of `s` of at most `max` bytes that ends on a character boundary.
fn prefix(s: &str, max: usize) -> &str {
    let mut end = max.min(s.len());
    while !s.is_char_boundary(end) {
        end -= 1;
    }
    &s[..end]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn short_text_is_quoted_whole() {
        assert_eq!(Bounded("jump").to_string(), "\"jump\"");
        assert_eq!(Bounded("a\nb\"").to_string(), "\"a\\nb\\\"\"");
        assert_eq!(Bounded("").to_string(), "\"\"");
    }

    #[test]
    fn long_text_is_a_prefix_and_its_length() {
        let big = "abc".repeat(349_526)[..1_048_576].to_owned();
        let shown = Bounded(&big).to_string();
        assert!(shown.starts_with("\"abcabc"), "{shown}");
        assert!(shown.ends_with("…\" (1048576 bytes)"), "{shown}");
        assert!(shown.len() < PREFIX_BYTES + 40, "{}", shown.len());
    }

    #[test]
    fn cuts_fall_on_character_boundaries() {
        let s = "é".repeat(100); // 2 bytes each
        let shown = Bounded(&s).to_string();
        assert!(shown.contains("(200 bytes)"), "{shown}");
        assert_eq!(shown.matches('é').count(), PREFIX_BYTES / 2);
        let s = format!("a{}", "é".repeat(100)); // boundary falls inside a character
        let c = cut(&s, 4);
        assert_eq!(c, "aé… (201 bytes)");
        assert_eq!(cut("short", 10), "short");
    }
}
