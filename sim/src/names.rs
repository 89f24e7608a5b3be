//! The one error of every name parser (`--fault`, `--move`, `--base`,
//! `--arm`, `--realism`, and the Python keywords that take the same names).

use core::fmt;

/// A name that is none of the known ones. It carries the name given and
/// the names it could have been, so a caller can print or match on them.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown {kind} '{name}' (known: {})", KnownList(known))]
pub struct UnknownName {
    /// What was being named ("fault", "move", "compliance", "realism").
    pub kind: &'static str,
    /// The name given.
    pub name: String,
    /// The names that are known, in listing order.
    pub known: Vec<&'static str>,
}

impl UnknownName {
    /// `name` is not a `kind`; `known` lists the `kind`s there are.
    pub fn new(
        kind: &'static str,
        name: &str,
        known: impl IntoIterator<Item = &'static str>,
    ) -> Self {
        Self {
            kind,
            name: name.to_string(),
            known: known.into_iter().collect(),
        }
    }
}

struct KnownList<'a>(&'a [&'static str]);

impl fmt::Display for KnownList<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (k, name) in self.0.iter().enumerate() {
            if k > 0 {
                f.write_str(", ")?;
            }
            f.write_str(name)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_message_names_the_kind_the_name_and_every_known_one() {
        let e = UnknownName::new("move", "sideways", ["climb", "descent"]);
        assert_eq!(
            e.to_string(),
            "unknown move 'sideways' (known: climb, descent)"
        );
        assert_eq!(e.known, ["climb", "descent"]);
        let none = UnknownName::new("fault", "x", []);
        assert_eq!(none.to_string(), "unknown fault 'x' (known: )");
    }
}
