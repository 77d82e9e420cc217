//! Enums that cross into Python, files and the CLI do so by snake_case name.
//!
//! [`named_enum!`] gives an enum its one name table: `as_str`, `FromStr` (an error naming
//! the argument and listing the names), and `NAMES` (for help texts and type stubs).

/// Implements `as_str`, `NAMES` and `FromStr` for a fieldless enum from one table.
///
/// `named_enum!(Frame, "frame", { Body => "body", Solver => "solver" });`
macro_rules! named_enum {
    ($ty:ident, $argument:literal, { $($variant:ident => $name:literal),+ $(,)? }) => {
        impl $ty {
            /// Every name, in declaration order.
            pub const NAMES: &'static [&'static str] = &[$($name),+];

            /// The snake_case name that crosses into Python, files and the CLI.
            pub fn as_str(self) -> &'static str {
                match self {
                    $(Self::$variant => $name),+
                }
            }
        }

        impl std::str::FromStr for $ty {
            type Err = crate::error::InputError;

            fn from_str(name: &str) -> crate::error::Result<Self> {
                match name {
                    $($name => Ok(Self::$variant),)+
                    _ => Err(crate::error::InputError::new(
                        $argument,
                        format!("must be one of {}, got {name:?}", Self::NAMES.join(", ")),
                    )),
                }
            }
        }

        impl std::fmt::Display for $ty {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(self.as_str())
            }
        }
    };
}

pub(crate) use named_enum;

#[cfg(test)]
mod tests {
    #[derive(Clone, Copy, Debug, PartialEq, Eq)]
    enum Colour {
        DeepRed,
        Blue,
    }
    super::named_enum!(Colour, "colour", { DeepRed => "deep_red", Blue => "blue" });

    #[test]
    fn names_round_trip_and_unknown_names_list_the_choices() {
        for (&name, value) in Colour::NAMES.iter().zip([Colour::DeepRed, Colour::Blue]) {
            assert_eq!(value.as_str(), name);
            assert_eq!(name.parse::<Colour>().unwrap(), value);
            assert_eq!(value.to_string(), name);
        }
        let e = "DeepRed".parse::<Colour>().unwrap_err();
        assert_eq!(e.argument, "colour");
        assert!(e.problem.contains("deep_red, blue"), "{}", e.problem);
    }
}
