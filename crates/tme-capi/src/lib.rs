//! The C ABI of tme-core: load a model file, predict one sample into a caller's
//! buffer, and run the control loop (filter -> predictor -> command mapping), from C or
//! C++. The header `include/tme.h` is generated from this file and the modules it
//! declares by cbindgen (`cbindgen.toml`; `tests/header.rs` fails if the committed
//! header differs).
//!
//! The rules every function keeps:
//!
//! - no panic crosses the boundary: each body runs inside `catch_unwind`, and a caught
//!   panic is the code [`TME_E_INTERNAL`];
//! - a null pointer is [`TME_E_NULL`], a length that is not the model's is
//!   [`TME_E_LENGTH`], checked before any pointer is read, so neither is undefined
//!   behaviour;
//! - on failure the message is kept per thread for [`tme_last_error_message`]; a
//!   successful call leaves it as it was;
//! - on success [`tme_predictor_predict`] and [`tme_controller_step`] allocate nothing
//!   (`tests/alloc.rs` counts);
//! - on any failure [`tme_controller_step`] still writes the safe command
//!   (`valid = 0`: zero velocity and rate, posture and hold state kept) when `out` is
//!   not null.
//!
//! docs/deploy.md describes linking, the error codes, ownership and threads.

#![deny(missing_docs)]
#![deny(unsafe_op_in_unsafe_fn)]

// cbindgen writes the header's constants, and its functions, in the order it reads
// them: the items of a file, then its modules in the order they are declared here. This
// order (error after controller, version last) keeps the header's order: the codes, then
// the `TME_HOLD_*` codes; the predictor's functions, the controller's,
// `tme_last_error_message`, `tme_version`. The blank lines keep rustfmt from sorting it.

mod codes;

mod raw;

mod predictor;

mod controller;

mod error;

pub use codes::{
    TME_E_ARGUMENT, TME_E_CONFIG, TME_E_FORMAT, TME_E_INTERNAL, TME_E_IO, TME_E_LENGTH,
    TME_E_NON_FINITE, TME_E_NULL, TME_E_OVERFLOW, TME_E_UNSUPPORTED, TME_OK,
};
pub use controller::{
    tme_controller_free, tme_controller_new, tme_controller_step, TmeCommand, TmeController,
    TME_FLAG_NOVEL_INPUT, TME_FLAG_SHIFT_MOVING, TME_HOLD_FREE, TME_HOLD_HOLDING,
    TME_HOLD_RELEASING,
};
pub use error::tme_last_error_message;
pub use predictor::{
    tme_predictor_free, tme_predictor_from_bytes, tme_predictor_load, tme_predictor_n_inputs,
    tme_predictor_n_outputs, tme_predictor_predict, TmePredictor,
};
pub use version::tme_version;

/// The library's version, in a module of its own declared last (see above).
mod version {
    use std::ffi::{c_char, CStr};

    /// The library's version, e.g. "0.1.0" (static; do not free).
    #[no_mangle]
    pub extern "C" fn tme_version() -> *const c_char {
        const VERSION: &CStr =
            match CStr::from_bytes_with_nul(concat!(env!("CARGO_PKG_VERSION"), "\0").as_bytes()) {
                Ok(v) => v,
                Err(_) => c"",
            };
        VERSION.as_ptr()
    }

    #[cfg(test)]
    mod tests {
        use super::*;

        #[test]
        fn version_matches_the_manifest() {
            // SAFETY: a static NUL-terminated string.
            let v = unsafe { CStr::from_ptr(tme_version()) };
            assert_eq!(v.to_str(), Ok(env!("CARGO_PKG_VERSION")));
        }
    }
}
