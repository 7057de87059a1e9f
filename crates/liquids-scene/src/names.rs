//! Command-line names of enumerations (`dog-dish`, `partial`, ...).

/// Implements `name()`, `Display` and `FromStr` (whose error lists the valid names) for a
/// fieldless enum with an `ALL` constant, from `Variant => "name"` pairs.
#[macro_export]
macro_rules! cli_names {
    ($ty:ident, $what:literal, { $($variant:ident => $name:literal),+ $(,)? }) => {
        impl $ty {
            /// The command-line name.
            pub fn name(self) -> &'static str {
                match self {
                    $($ty::$variant => $name),+
                }
            }
        }

        impl ::std::fmt::Display for $ty {
            fn fmt(&self, f: &mut ::std::fmt::Formatter<'_>) -> ::std::fmt::Result {
                f.write_str(self.name())
            }
        }

        impl ::std::str::FromStr for $ty {
            type Err = $crate::Error;
            fn from_str(s: &str) -> ::std::result::Result<Self, $crate::Error> {
                Self::ALL.iter().copied().find(|k| k.name() == s).ok_or_else(|| {
                    $crate::Error::UnknownName {
                        what: $what,
                        given: s.to_string(),
                        valid: Self::ALL.iter().map(|k| k.name()).collect::<Vec<_>>().join(", "),
                    }
                })
            }
        }
    };
}
