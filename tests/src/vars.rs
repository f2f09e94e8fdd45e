//! Environment variables for a test, without touching the process's own:
//! code that reads its settings through a `var: impl Fn(&str) ->
//! Option<String>` (as `std::env::var(name).ok()` in the binary) gets this
//! lookup instead, so tests running in parallel never see each other's.

/// A lookup of `pairs` (name, value); a name not in it is unset.
pub fn lookup<'a>(pairs: &'a [(&'a str, &'a str)]) -> impl Fn(&str) -> Option<String> + 'a {
    |name| {
        pairs
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, v)| (*v).to_owned())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn named_variables_are_set_and_others_unset() {
        let var = lookup(&[("A", "1"), ("B", "")]);
        assert_eq!(var("A").as_deref(), Some("1"));
        assert_eq!(var("B").as_deref(), Some(""));
        assert_eq!(var("C"), None);
    }
}
