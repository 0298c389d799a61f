//! The one error of a value a check refuses: a scenario field, a `[limits]` entry, a
//! scheme's parameter. Every check of the scenario file and of the tables in it returns
//! a [`FieldError`], so that every refusal reads the same way: the field, then what is
//! wrong with it, on one line.

/// A refused value: the dotted path of its field as written in the scenario file
/// (`master.Mm`, `limits.slave.force_n`, `schemes.wave.b`) and what is wrong with it.
/// It displays as `<field>: <problem>`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{field}: {problem}")]
pub struct FieldError {
    /// The dotted path of the field.
    pub field: String,
    /// What is wrong with its value, one line.
    pub problem: String,
}

impl FieldError {
    /// The error of `field`.
    pub fn new(field: impl Into<String>, problem: impl Into<String>) -> Self {
        Self { field: field.into(), problem: problem.into() }
    }

    /// The error of the table at `table` from the text of a check that reached it only
    /// as text (serde keeps only the message of a `TryFrom` error): a message
    /// `<name>: <problem>` whose `<name>` is a field name, as a [`FieldError`] of the
    /// table's own field displays, names `table.<name>`; any other message (an unknown
    /// key, a wrong type) names the table itself.
    pub fn in_table(table: &str, message: &str) -> Self {
        let is_name = |name: &str| {
            !name.is_empty()
                && !name.starts_with(|c: char| c.is_ascii_digit() || c == '.')
                && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '.')
        };
        match message.split_once(": ") {
            Some((name, problem)) if is_name(name) => Self::new(format!("{table}.{name}"), problem),
            _ => Self::new(table, message),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_field_error_reads_field_then_problem() {
        assert_eq!(
            FieldError::new("master.Mm", "must be positive, got 0").to_string(),
            "master.Mm: must be positive, got 0"
        );
    }

    #[test]
    fn a_message_naming_a_field_of_the_table_names_it_under_the_table() {
        let own = FieldError::new("b", "must be positive, got 0").to_string();
        assert_eq!(
            FieldError::in_table("schemes.wave", &own),
            FieldError::new("schemes.wave.b", "must be positive, got 0")
        );
        for other in ["unknown field `gain`, expected `b`", "invalid type: string \"x\", expected f64", "no colon"] {
            assert_eq!(FieldError::in_table("schemes.wave", other), FieldError::new("schemes.wave", other));
        }
    }
}
