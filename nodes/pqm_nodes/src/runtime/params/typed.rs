//! Parameters declared once, as a struct, in the manner of ros2_control's
//! generate_parameter_library and r2r's `RosParams`: [`declare_params!`]
//! writes the struct (each field's doc comment is its description), its
//! table of [`ParamSpec`]s (name, type, default, range, description,
//! read-only or dynamic) that the node declares, and `read`, which takes
//! the resolved values back into the struct. The name is the field's, the
//! ROS 2 type follows from the Rust type ([`ParamType`]), and the default
//! is an expression (a preset's field where the learner has one), so
//! nothing is said twice.

use ros2_client::ParameterValue as V;

/// A Rust type a parameter holds: stored as one ROS 2 value, read back.
pub trait ParamType: Sized {
    /// The value as declared.
    fn to_value(self) -> V;
    /// The resolved value (of the declared type: [`super::Params::resolve`]
    /// checked it against the default's; another is a programming error).
    fn from_value(name: &str, value: &V) -> Self;
}

/// The panic of a value that is not of the declared type.
fn mistyped(name: &str, value: &V, wanted: &str) -> ! {
    panic!(
        "parameter `{name}` is {}, declared {wanted}",
        super::type_name(value)
    )
}

macro_rules! param_type {
    ($ty:ty, $variant:ident, $wanted:literal, |$x:ident| $to:expr, |$v:ident| $from:expr) => {
        impl ParamType for $ty {
            fn to_value(self) -> V {
                let $x = self;
                V::$variant($to)
            }
            fn from_value(name: &str, value: &V) -> Self {
                match value {
                    V::$variant($v) => $from,
                    other => mistyped(name, other, $wanted),
                }
            }
        }
    };
}

param_type!(bool, Boolean, "bool", |x| x, |v| *v);
param_type!(String, String, "string", |x| x, |v| v.clone());
param_type!(i64, Integer, "integer", |x| x, |v| *v);
param_type!(u64, Integer, "integer", |x| x as i64, |v| *v as u64);
param_type!(usize, Integer, "integer", |x| x as i64, |v| *v as usize);
param_type!(u32, Integer, "integer", |x| i64::from(x), |v| *v as u32);
param_type!(f64, Double, "double", |x| x, |v| *v);
// The shortest decimal of an f32 as the double declared: 0.05, not
// 0.05000000074505806.
param_type!(
    f32,
    Double,
    "double",
    |x| x.to_string().parse().expect("an f32's decimal is a double"),
    |v| *v as f32
);
param_type!(Vec<String>, StringArray, "string[]", |x| x, |v| v.clone());
param_type!(Vec<f64>, DoubleArray, "double[]", |x| x, |v| v.clone());
param_type!(
    Vec<usize>,
    IntegerArray,
    "integer[]",
    |x| x.into_iter().map(|n| n as i64).collect(),
    |v| v.iter().map(|&n| n as usize).collect()
);

/// Declares a node's parameters once, as a struct:
///
/// ```ignore
/// declare_params! {
///     /// trainer_node's own parameters.
///     pub struct TrainerParams {
///         /// seconds between checkpoints
///         checkpoint_period_s: f64 = 30.0, Range::Double(0.1, 86_400.0);
///         /// training: probability of a uniform random action
///         random_eps: f64 = 0.3, Range::Double(0.0, 1.0), dynamic;
///     }
/// }
/// ```
///
/// gives `TrainerParams { pub checkpoint_period_s: f64, .. }`,
/// `TrainerParams::specs()` (the [`ParamSpec`](super::ParamSpec) table,
/// read-only unless marked `dynamic`) and `TrainerParams::read(&params)`.
#[macro_export]
macro_rules! declare_params {
    (
        $(#[$meta:meta])*
        $vis:vis struct $name:ident {
            $(
                $(#[doc = $doc:literal])*
                $field:ident : $ty:ty = $default:expr, $range:expr $(, $flag:ident)? ;
            )*
        }
    ) => {
        $(#[$meta])*
        #[derive(Debug, Clone, PartialEq)]
        $vis struct $name {
            $( $(#[doc = $doc])* pub $field: $ty, )*
        }

        impl $name {
            /// The declarations: name, type, default, range, description.
            pub fn specs() -> Vec<$crate::runtime::params::ParamSpec> {
                vec![$(
                    $crate::runtime::params::ParamSpec::new(
                        stringify!($field),
                        $crate::runtime::params::ParamType::to_value(<$ty>::from($default)),
                        $range,
                        concat!($($doc),*).trim(),
                    ) $( .$flag() )?
                ),*]
            }

            /// The resolved values (of a node that declared [`Self::specs`]).
            pub fn read(params: &$crate::runtime::params::Params) -> Self {
                Self {
                    $( $field: $crate::runtime::params::ParamType::from_value(
                        stringify!($field),
                        params.get(stringify!($field)),
                    ), )*
                }
            }
        }
    };
}

/// Declares an enum a string parameter names, one spelling per variant:
///
/// ```ignore
/// param_enum! {
///     /// When a step is taken.
///     pub enum ClockMode {
///         /// after the step's action arrived
///         Lockstep = "lockstep",
///         Realtime = "realtime",
///     }
/// }
/// ```
///
/// gives the enum with `NAMES` (for `Range::OneOf`), `as_str` and its
/// [`ParamType`], so a node matches on variants, never on strings.
#[macro_export]
macro_rules! param_enum {
    (
        $(#[$meta:meta])*
        $vis:vis enum $name:ident {
            $( $(#[doc = $doc:literal])* $variant:ident = $text:literal ),* $(,)?
        }
    ) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq)]
        $vis enum $name {
            $( $(#[doc = $doc])* $variant, )*
        }

        impl $name {
            /// Every spelling, in declaration order.
            pub const NAMES: &'static [&'static str] = &[$($text),*];

            /// The parameter's spelling of this variant.
            pub fn as_str(self) -> &'static str {
                match self { $( $name::$variant => $text, )* }
            }
        }

        impl $crate::runtime::params::ParamType for $name {
            fn to_value(self) -> ros2_client::ParameterValue {
                ros2_client::ParameterValue::String(self.as_str().to_string())
            }
            fn from_value(name: &str, value: &ros2_client::ParameterValue) -> Self {
                match value {
                    $( ros2_client::ParameterValue::String(s) if s == $text => $name::$variant, )*
                    other => panic!(
                        "parameter `{name}` is {other:?}, declared one of {:?}",
                        Self::NAMES
                    ),
                }
            }
        }
    };
}
