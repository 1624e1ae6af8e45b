//! Near-miss name suggestions ("did you mean ...?") for suite keys, scenario fields, method
//! and parameter names: the candidate within a small edit distance, or one that the given
//! name is a prefix of. Comparison ignores case.

/// Levenshtein distance.
#[must_use]
pub fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut cur = vec![i + 1; b.len() + 1];
        for (j, cb) in b.iter().enumerate() {
            cur[j + 1] = (prev[j] + usize::from(ca != *cb))
                .min(prev[j + 1] + 1)
                .min(cur[j] + 1);
        }
        prev = cur;
    }
    prev[b.len()]
}

/// The closest of `candidates` to `name`, when close enough to be a typo.
#[must_use]
pub fn suggest_name<'a>(name: &str, candidates: impl IntoIterator<Item = &'a str>) -> Option<String> {
    let candidates: Vec<&str> = candidates.into_iter().collect();
    let lower = name.to_lowercase();
    candidates
        .iter()
        .map(|c| (edit_distance(&lower, &c.to_lowercase()), *c))
        .filter(|(d, c)| *d <= 2.max(c.len() / 3))
        .min_by_key(|(d, _)| *d)
        // A truncated name (`pitch_amp`) is a near miss too.
        .or_else(|| {
            (name.len() >= 3)
                .then(|| candidates.iter().find(|c| c.starts_with(name)).map(|c| (0, *c)))
                .flatten()
        })
        .map(|(_, c)| c.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn suggests_typos_and_prefixes_but_not_strangers() {
        assert_eq!(edit_distance("levles", "levels"), 2);
        assert_eq!(
            suggest_name("levles", ["levels", "winsize"]).as_deref(),
            Some("levels")
        );
        assert_eq!(
            suggest_name("PYR_SCALE", ["pyr_scale"]).as_deref(),
            Some("pyr_scale")
        );
        assert_eq!(
            suggest_name("pitch_amp", ["pitch_amplitude_deg"]).as_deref(),
            Some("pitch_amplitude_deg")
        );
        assert_eq!(suggest_name("zzz", ["levels", "winsize"]), None);
    }
}
