//! Every status the service returns is made here, so that none carries more than
//! [`MAX_MESSAGE_BYTES`]: gRPC clients refuse oversized metadata, and then the user sees
//! "metadata size exceeds hard limit" instead of what was wrong.

use tonic::{Code, Status};

/// The longest status message, bytes.
pub const MAX_MESSAGE_BYTES: usize = 1024;

const CUT_NOTE: &str = "... (message cut at 1 KiB)";

/// A status with `message` cut to [`MAX_MESSAGE_BYTES`] at a character boundary.
///
/// A `%` is sent escaped: tonic percent-encodes a message but leaves `%` as it is, so a
/// client would decode quoted input such as `%ab` into a byte that is not UTF-8 and fail
/// the whole status as UNKNOWN.
pub fn bounded(code: Code, message: impl Into<String>) -> Status {
    let mut message = message.into();
    if message.len() > MAX_MESSAGE_BYTES {
        let mut cut = MAX_MESSAGE_BYTES - CUT_NOTE.len();
        while !message.is_char_boundary(cut) {
            cut -= 1;
        }
        message.truncate(cut);
        message.push_str(CUT_NOTE);
    }
    Status::new(code, message.replace('%', "%25"))
}

/// INVALID_ARGUMENT.
pub fn invalid_argument(message: impl Into<String>) -> Status {
    bounded(Code::InvalidArgument, message)
}

/// NOT_FOUND.
pub fn not_found(message: impl Into<String>) -> Status {
    bounded(Code::NotFound, message)
}

/// RESOURCE_EXHAUSTED.
pub fn resource_exhausted(message: impl Into<String>) -> Status {
    bounded(Code::ResourceExhausted, message)
}

/// FAILED_PRECONDITION.
pub fn failed_precondition(message: impl Into<String>) -> Status {
    bounded(Code::FailedPrecondition, message)
}

/// CANCELLED.
pub fn cancelled(message: impl Into<String>) -> Status {
    bounded(Code::Cancelled, message)
}

/// UNAUTHENTICATED.
pub fn unauthenticated(message: impl Into<String>) -> Status {
    bounded(Code::Unauthenticated, message)
}

/// INTERNAL.
pub fn internal(message: impl Into<String>) -> Status {
    bounded(Code::Internal, message)
}

/// UNAVAILABLE.
pub fn unavailable(message: impl Into<String>) -> Status {
    bounded(Code::Unavailable, message)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn long_messages_are_cut_within_the_bound_at_a_character() {
        let s = invalid_argument("ü".repeat(4000));
        assert!(
            s.message().len() <= MAX_MESSAGE_BYTES,
            "{}",
            s.message().len()
        );
        assert!(s.message().ends_with(CUT_NOTE));
        assert_eq!(s.code(), Code::InvalidArgument);
        let short = not_found("no pack `x`");
        assert_eq!(short.message(), "no pack `x`");
        assert_eq!(
            not_found("`%ab`").message(),
            "`%25ab`",
            "escaped for the wire"
        );
    }
}
