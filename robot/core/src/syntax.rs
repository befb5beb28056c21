//! A payload that is not JSON: where and why (the scanner's and the number parser's error).

/// Where and why a payload is not JSON.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SyntaxError {
    /// Byte offset.
    pub at: usize,
    pub what: &'static str,
}

pub(crate) fn err<T>(at: usize, what: &'static str) -> Result<T, SyntaxError> {
    Err(SyntaxError { at, what })
}
