//! The laneplay plugin ABI, version 1, seen from Rust.
//!
//! Driver-decision models are shared libraries loaded by the engine at run time, so that
//! anyone can write one, in any language, without rebuilding the engine. The contract is the
//! hand-written C header `include/laneplay_plugin.h`; this crate holds
//!
//! - [`ffi`]: its `#[repr(C)]` mirror (checked field by field against the header by
//!   `tests/layout.rs`), used by the engine to call plugins, and
//! - [`sdk`]: a safe layer for writing plugins in Rust. Implement [`DriverModel`], invoke
//!   [`export_plugin!`] once and build the crate as a `cdylib`; the SDK owns every `unsafe`
//!   line, catches panics, checks pointers and strides, and writes errors into the host's
//!   buffer.
//!
//! A complete plugin (`Cargo.toml`: `crate-type = ["cdylib"]`, dependencies `laneplay-abi`,
//! `serde`):
//!
//! ```
//! use laneplay_abi::{CreateContext, DriverModel, LP_LONG_SPEED, LpDecision, LpObservation, Tick};
//!
//! /// Cruise at a fraction of each driver's desired speed, in the current lane.
//! struct Cruise {
//!     fraction: f64,
//! }
//!
//! #[derive(serde::Deserialize)]
//! #[serde(default, deny_unknown_fields)]
//! struct Config {
//!     fraction: f64,
//! }
//!
//! impl Default for Config {
//!     fn default() -> Self {
//!         Config { fraction: 0.9 }
//!     }
//! }
//!
//! impl DriverModel for Cruise {
//!     fn create(ctx: &CreateContext) -> Result<Self, String> {
//!         let config: Config = ctx.config()?;
//!         let fraction = config.fraction;
//!         if !(fraction > 0.0 && fraction <= 1.0) {
//!             return Err(format!("config key `fraction` must be in (0, 1], got {fraction}"));
//!         }
//!         Ok(Cruise { fraction })
//!     }
//!
//!     fn decide(
//!         &mut self,
//!         _tick: &Tick,
//!         obs: &[LpObservation],
//!         out: &mut [LpDecision],
//!     ) -> Result<(), String> {
//!         for (o, d) in obs.iter().zip(out) {
//!             // target_lane is preset to the current lane: leaving it keeps the lane.
//!             d.long_mode = LP_LONG_SPEED;
//!             d.long_value = self.fraction * o.desired_speed_mps;
//!         }
//!         Ok(())
//!     }
//! }
//!
//! laneplay_abi::export_plugin!(
//!     Cruise,
//!     id = "org.example.cruise",
//!     version = env!("CARGO_PKG_VERSION"),
//!     description = "cruise at a fraction of the desired speed, keep the lane",
//! );
//! # let d = unsafe { &*laneplay_plugin_entry_v1() };
//! # assert_eq!(d.abi_major, laneplay_abi::LP_ABI_MAJOR);
//! ```
//!
//! `docs/plugins.md` in the repository covers the whole contract (lifecycle, fields, rules,
//! building and loading) for Rust and C authors.

pub mod ffi;
pub mod sdk;

pub use ffi::*;
pub use sdk::{CreateContext, DriverModel, Tick, TraceChannel};

/// Export a [`DriverModel`] as this library's plugin.
///
/// ```text
/// laneplay_abi::export_plugin!(MyModel, id = "org.example.my_model",
///     version = env!("CARGO_PKG_VERSION"), description = "one line");
/// ```
///
/// Emits the one exported symbol, `laneplay_plugin_entry_v1`, returning a static descriptor
/// whose strings are NUL-terminated at compile time and whose function table is the SDK's
/// trampolines instantiated for the model. `id`, `version` and `description` must be string
/// literals or macros that expand to one (`env!`, `concat!`); `description` is optional. Use
/// it once per library: the symbol name is fixed, so a second use does not link.
///
/// A model that logs why it decided declares a trace channel (ABI 1.1) and calls
/// [`Tick::emit_trace`] from `decide` when [`Tick::trace_wanted`]:
///
/// ```ignore
/// laneplay_abi::export_plugin!(Model, id = "org.example.m", version = "1.0.0",
///     trace = { topic = "/m/why", schema_name = "example.Why", schema_encoding = "protobuf",
///               message_encoding = "protobuf", schema = FILE_DESCRIPTOR_SET_BYTES });
/// ```
///
/// It works in crates with `#![deny(unsafe_code)]` (it allows the one `no_mangle` it needs).
#[macro_export]
macro_rules! export_plugin {
    (@description) => {
        ::core::option::Option::None
    };
    (@description $description:expr) => {
        ::core::option::Option::Some($crate::sdk::__static_cstr(::core::concat!(
            $description,
            "\0"
        )))
    };
    (@trace) => {
        ::core::option::Option::None
    };
    (@trace $topic:expr, $schema_name:expr, $schema_encoding:expr, $message_encoding:expr, $schema:expr) => {
        ::core::option::Option::Some($crate::sdk::TraceChannel {
            topic: $crate::sdk::__static_cstr(::core::concat!($topic, "\0")),
            schema_name: $crate::sdk::__static_cstr(::core::concat!($schema_name, "\0")),
            schema_encoding: $crate::sdk::__static_cstr(::core::concat!($schema_encoding, "\0")),
            message_encoding: $crate::sdk::__static_cstr(::core::concat!($message_encoding, "\0")),
            schema: $schema,
        })
    };
    ($model:ty, id = $id:expr, version = $version:expr $(, description = $description:expr)?
     $(, trace = { topic = $topic:expr, schema_name = $schema_name:expr,
                   schema_encoding = $schema_encoding:expr, message_encoding = $message_encoding:expr,
                   schema = $schema:expr $(,)? })? $(,)?) => {
        /// The laneplay plugin entry point (ABI v1).
        #[allow(unsafe_code)]
        #[unsafe(no_mangle)]
        pub extern "C" fn laneplay_plugin_entry_v1() -> *const $crate::ffi::LpPluginV1 {
            static DESCRIPTOR: $crate::ffi::LpPluginV1 = $crate::sdk::descriptor::<$model>(
                $crate::sdk::__static_cstr(::core::concat!($id, "\0")),
                $crate::sdk::__static_cstr(::core::concat!($version, "\0")),
                $crate::export_plugin!(@description $($description)?),
                $crate::export_plugin!(@trace $($topic, $schema_name, $schema_encoding, $message_encoding, $schema)?),
            );
            &DESCRIPTOR
        }
    };
}
