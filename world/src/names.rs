//! Names for the fieldless enums the command line, the JSON files and the docs spell out.

/// Gives a fieldless enum its names: `ALL` (every variant, in the order listed), `name()`,
/// [`Display`](std::fmt::Display) by that name, and [`FromStr`](std::str::FromStr) from it, whose
/// error names what was being parsed and lists the known names, as `--help` and a bad flag show them:
///
/// ```
/// #[derive(Debug, Clone, Copy, PartialEq)]
/// enum Side { Near, FarAway }
///
/// obm_world::named_enum!(Side, "side", { Near => "near", FarAway => "far-away" });
///
/// assert_eq!(Side::ALL, [Side::Near, Side::FarAway]);
/// assert_eq!("far-away".parse::<Side>(), Ok(Side::FarAway));
/// assert_eq!(Side::Near.to_string(), "near");
/// assert_eq!("far".parse::<Side>().unwrap_err(), r#"unknown side "far" (known: near, far-away)"#);
/// ```
///
/// Serde's names come from the enum's own `#[serde(rename_all)]`, not from here.
#[macro_export]
macro_rules! named_enum {
    ($ty:ident, $what:literal, { $($variant:ident => $name:literal),+ $(,)? }) => {
        impl $ty {
            /// Every variant, in the order listed (the order `--help` and parse errors list them in).
            pub const ALL: [$ty; [$(stringify!($variant)),+].len()] = [$($ty::$variant),+];

            /// The name the command line, the JSON files and the docs use.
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
            type Err = String;

            fn from_str(s: &str) -> ::std::result::Result<Self, String> {
                <$ty>::ALL.into_iter().find(|v| v.name() == s).ok_or_else(|| {
                    let known: Vec<&str> = <$ty>::ALL.iter().map(|v| v.name()).collect();
                    format!("unknown {} {s:?} (known: {})", $what, known.join(", "))
                })
            }
        }
    };
}
