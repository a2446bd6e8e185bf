//! How a call fails: [`Failure`] (a code and its message; the code of each tme-core
//! error), the `catch_unwind` guards every body runs in, and the message of the last
//! failed call on this thread with its accessor [`tme_last_error_message`].

use std::cell::RefCell;
use std::ffi::{c_char, CString};
use std::panic::{catch_unwind, AssertUnwindSafe};

use tme_core::Error;

use crate::codes::{
    TME_E_ARGUMENT, TME_E_CONFIG, TME_E_FORMAT, TME_E_INTERNAL, TME_E_IO, TME_E_LENGTH,
    TME_E_NON_FINITE, TME_E_NULL, TME_E_OVERFLOW, TME_E_UNSUPPORTED, TME_OK,
};

/// A failed call: its code and message. Built only on failure (it allocates).
pub(crate) struct Failure {
    code: i32,
    message: String,
}

impl Failure {
    pub(crate) fn new(code: i32, message: impl Into<String>) -> Failure {
        Failure {
            code,
            message: message.into(),
        }
    }

    pub(crate) fn null(argument: &str) -> Failure {
        Failure::new(
            TME_E_NULL,
            format!("`{argument}`: expected a non-null pointer, found NULL"),
        )
    }

    pub(crate) fn length(argument: &str, expected: usize, what: &str, found: usize) -> Failure {
        Failure::new(
            TME_E_LENGTH,
            format!("`{argument}`: expected {expected} ({what}), found {found}"),
        )
    }

    pub(crate) fn misaligned(argument: &str, ty: &str) -> Failure {
        Failure::new(
            TME_E_ARGUMENT,
            format!("`{argument}`: expected a pointer aligned for {ty}, found a misaligned one"),
        )
    }
}

impl From<Error> for Failure {
    fn from(e: Error) -> Failure {
        let code = match &e {
            Error::Io { .. } | Error::NotAFile { .. } => TME_E_IO,
            Error::Format(_) => TME_E_FORMAT,
            Error::Shape { .. } => TME_E_LENGTH,
            Error::NonFinite { .. } => TME_E_NON_FINITE,
            Error::Overflow { .. } => TME_E_OVERFLOW,
            Error::Unsupported { .. } => TME_E_UNSUPPORTED,
            Error::Config { .. } => TME_E_CONFIG,
            _ => TME_E_INTERNAL,
        };
        Failure::new(code, e.to_string())
    }
}

thread_local! {
    /// The message of the last failed call on this thread (NUL-terminated).
    static LAST_ERROR: RefCell<Option<CString>> = const { RefCell::new(None) };
}

fn set_last_error(message: &str) {
    // An interior NUL (a JSON string can hold one) would cut the message short.
    let text = CString::new(message.replace('\0', "\\0")).unwrap_or_default();
    let _ = LAST_ERROR.try_with(|m| *m.borrow_mut() = Some(text));
}

/// Runs `body` with every panic caught: its code, the failure's message kept for
/// [`tme_last_error_message`]. Success touches nothing (no allocation).
pub(crate) fn guard(body: impl FnOnce() -> Result<(), Failure>) -> i32 {
    match catch_unwind(AssertUnwindSafe(body)) {
        Ok(Ok(())) => TME_OK,
        Ok(Err(failure)) => {
            set_last_error(&failure.message);
            failure.code
        }
        Err(payload) => {
            let what = payload
                .downcast_ref::<&str>()
                .copied()
                .or_else(|| payload.downcast_ref::<String>().map(String::as_str))
                .unwrap_or("a panic");
            set_last_error(&format!(
                "internal error (a bug in tme, please report it): {what}"
            ));
            TME_E_INTERNAL
        }
    }
}

/// As [`guard`], for functions that return a value rather than a code.
pub(crate) fn guard_value<T>(fallback: T, body: impl FnOnce() -> T) -> T {
    catch_unwind(AssertUnwindSafe(body)).unwrap_or(fallback)
}

/// The message of the last failed call on this thread, as UTF-8 text; "" if no call has
/// failed on it. Owned by the library: do not free it. Valid until the next call into
/// the library on this thread (a successful call leaves it as it was).
#[no_mangle]
pub extern "C" fn tme_last_error_message() -> *const c_char {
    guard_value(c"".as_ptr(), || {
        LAST_ERROR
            .try_with(|m| m.borrow().as_ref().map_or(c"".as_ptr(), |s| s.as_ptr()))
            .unwrap_or(c"".as_ptr())
    })
}

#[cfg(test)]
mod tests {
    use std::ffi::CStr;

    use super::*;

    fn last_error() -> String {
        // SAFETY: the returned pointer is a NUL-terminated string owned by the library,
        // valid until the next call on this thread; copied at once.
        unsafe { CStr::from_ptr(tme_last_error_message()) }
            .to_string_lossy()
            .into_owned()
    }

    #[test]
    fn a_panic_is_caught_and_reported() {
        let code = guard(|| panic!("boom"));
        assert_eq!(code, TME_E_INTERNAL);
        assert!(last_error().contains("boom"), "{}", last_error());
        let code = guard(|| panic!("{}", String::from("formatted")));
        assert_eq!(code, TME_E_INTERNAL);
        assert!(last_error().contains("formatted"));
        assert_eq!(guard_value(7, || panic!("value")), 7);
    }

    #[test]
    fn success_keeps_the_last_message() {
        assert_eq!(guard(|| Err(Failure::new(TME_E_IO, "first"))), TME_E_IO);
        assert_eq!(guard(|| Ok(())), TME_OK);
        assert_eq!(last_error(), "first");
    }

    #[test]
    fn interior_nul_does_not_cut_the_message() {
        assert_eq!(
            guard(|| Err(Failure::new(TME_E_CONFIG, "a\0b"))),
            TME_E_CONFIG
        );
        assert_eq!(last_error(), "a\\0b");
    }
}
