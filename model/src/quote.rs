//! Quoting user input in error messages without echoing it unbounded: a status message
//! that quotes an 8 MiB field is refused by gRPC clients, and the user never sees it.

/// Quoted input is cut to this many characters.
pub const MAX_QUOTE_CHARS: usize = 120;

/// `input` cut to [`MAX_QUOTE_CHARS`] characters, saying how much was left out.
pub fn quote(input: &str) -> String {
    cut(input, MAX_QUOTE_CHARS)
}

/// `text` cut to `max_chars` characters, saying how much was left out.
pub fn cut(text: &str, max_chars: usize) -> String {
    match text.char_indices().nth(max_chars) {
        None => text.to_string(),
        Some((cut, _)) => format!("{}... ({} more bytes)", &text[..cut], text.len() - cut),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn short_input_is_kept_and_long_input_is_cut_at_a_character() {
        assert_eq!(quote("nmc-pouch"), "nmc-pouch");
        let long = "é".repeat(1000);
        let q = quote(&long);
        assert!(q.starts_with(&"é".repeat(MAX_QUOTE_CHARS)));
        assert!(q.ends_with("... (1760 more bytes)"), "{q}");
        assert_eq!(
            quote(&"a".repeat(MAX_QUOTE_CHARS)),
            "a".repeat(MAX_QUOTE_CHARS)
        );
    }
}
