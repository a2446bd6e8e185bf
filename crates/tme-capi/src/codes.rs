//! The return codes of the C ABI: [`TME_OK`] and the negative `TME_E_*` codes (the
//! header's `#define`s).

/// Success.
pub const TME_OK: i32 = 0;
/// A pointer argument that must not be null was null.
pub const TME_E_NULL: i32 = -1;
/// A length argument is not the one the model needs (`n_x`, `n_out`, `n`).
pub const TME_E_LENGTH: i32 = -2;
/// An input value is NaN or infinite.
pub const TME_E_NON_FINITE: i32 = -3;
/// Every input was finite, but a result left the floating-point range (the prediction,
/// or the command mapping of a control step).
pub const TME_E_OVERFLOW: i32 = -4;
/// A file could not be read (missing, no permission, not a regular file).
pub const TME_E_IO: i32 = -5;
/// The model file is malformed or not a tme model file (format v1).
pub const TME_E_FORMAT: i32 = -6;
/// The control configuration is invalid JSON, has a bad key or value, or does not fit
/// the model.
pub const TME_E_CONFIG: i32 = -7;
/// The operation does not exist for this kind of model (a controller for a tlr
/// classifier is reported as [`TME_E_CONFIG`]).
pub const TME_E_UNSUPPORTED: i32 = -8;
/// An argument is unusable for another reason: a misaligned pointer, input and output
/// buffers that overlap, a path that is not valid for this platform.
pub const TME_E_ARGUMENT: i32 = -9;
/// A bug in tme: a panic was caught at the boundary, or an error the ABI does not know.
pub const TME_E_INTERNAL: i32 = -10;
