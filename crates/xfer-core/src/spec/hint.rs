//! "Did you mean" suggestions: the closest known name by edit distance.

/// Levenshtein distance between two strings (in chars), from `strsim`.
pub fn distance(a: &str, b: &str) -> usize {
    strsim::levenshtein(a, b)
}

/// The closest candidate within a third of the word's length (at least 2 edits).
pub fn did_you_mean<'a>(
    word: &str,
    candidates: impl IntoIterator<Item = &'a str>,
) -> Option<&'a str> {
    let limit = (word.chars().count() / 3).max(2);
    candidates
        .into_iter()
        .map(|c| (distance(word, c), c))
        .filter(|(d, _)| *d <= limit)
        .min_by_key(|(d, _)| *d)
        .map(|(_, c)| c)
}

/// At most this many names are listed in a hint.
pub const MAX_LISTED: usize = 8;

/// Up to `MAX_LISTED` names, comma-separated, then how many more there are.
pub fn listing<S: AsRef<str>>(names: &[S]) -> String {
    let shown: Vec<&str> = names.iter().take(MAX_LISTED).map(AsRef::as_ref).collect();
    let mut s = shown.join(", ");
    if names.len() > MAX_LISTED {
        s.push_str(&format!(" … and {} more", names.len() - MAX_LISTED));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn suggests_close_names_only() {
        assert_eq!(distance("kitten", "sitting"), 3);
        assert_eq!(
            did_you_mean("lefty", ["right", "left", "left2"]),
            Some("left")
        );
        assert_eq!(
            did_you_mean("iteratons", ["iterations", "init"]),
            Some("iterations")
        );
        assert_eq!(did_you_mean("zzz", ["right", "left"]), None);
    }

    #[test]
    fn long_lists_are_cut() {
        assert_eq!(listing(&["a", "b"]), "a, b");
        let many: Vec<String> = (0..1000).map(|i| format!("s{i}")).collect();
        assert_eq!(
            listing(&many),
            "s0, s1, s2, s3, s4, s5, s6, s7 … and 992 more"
        );
    }
}
