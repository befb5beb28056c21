//! A bounded JSON checker and top-level reader: no allocation, no recursion.
//!
//! Why not serde-json-core's decoder: robot/PROTOCOL.md's checks are those of the trainer's
//! decoder (`quaid_robot::wire`, serde_json), and the robot must refuse exactly what it refuses,
//! with the same kind: the whole payload must be valid JSON, unknown fields included (their
//! UTF-8, their escapes: a lone surrogate is no character), `v` must come first, a counter over
//! 2^53 − 1 is `out_of_range` before any type error, a target array of the wrong size is
//! `wrong_length`, not `malformed`, and each number must become the same `f32` as serde_json
//! makes of it. serde-json-core skips unknown fields unchecked, parses floats its own way and
//! reports no lengths, so this module follows serde_json's grammar and number rules instead
//! (ported from serde_json 1.0's `de.rs` and `read.rs`, without `float_roundtrip`, the feature
//! set the trainer builds); `tests/tests/core_parity.rs` checks it against serde_json.

use crate::number::{Num, number};
pub use crate::syntax::SyntaxError;
use crate::syntax::err;

/// serde_json's nesting limit: entering the 128th level of arrays and objects is an error.
const MAX_DEPTH: u32 = 128;

fn is_ws(b: u8) -> bool {
    matches!(b, b' ' | b'\n' | b'\t' | b'\r')
}

fn skip_ws(b: &[u8], mut i: usize) -> usize {
    while i < b.len() && is_ws(b[i]) {
        i += 1;
    }
    i
}

fn hex4(b: &[u8], i: usize) -> Result<u16, SyntaxError> {
    if i + 4 > b.len() {
        return err(b.len(), "EOF in a \\u escape");
    }
    let mut n = 0u16;
    for &c in &b[i..i + 4] {
        let d = match c {
            b'0'..=b'9' => c - b'0',
            b'a'..=b'f' => c - b'a' + 10,
            b'A'..=b'F' => c - b'A' + 10,
            _ => return err(i, "invalid escape"),
        };
        n = n << 4 | u16::from(d);
    }
    Ok(n)
}

/// Checks the string starting at `b[i] == '"'`; returns the index after its closing quote.
/// Calls `out` with each decoded character (for keys).
fn string(b: &[u8], mut i: usize, out: &mut impl FnMut(char)) -> Result<usize, SyntaxError> {
    i += 1;
    loop {
        let Some(&c) = b.get(i) else { return err(i, "EOF while parsing a string") };
        match c {
            b'"' => return Ok(i + 1),
            b'\\' => {
                let Some(&e) = b.get(i + 1) else { return err(i + 1, "EOF while parsing a string") };
                i += 2;
                let ch = match e {
                    b'"' => '"',
                    b'\\' => '\\',
                    b'/' => '/',
                    b'b' => '\u{8}',
                    b'f' => '\u{c}',
                    b'n' => '\n',
                    b'r' => '\r',
                    b't' => '\t',
                    b'u' => {
                        let n = hex4(b, i)?;
                        i += 4;
                        if (0xDC00..=0xDFFF).contains(&n) {
                            return err(i, "lone surrogate in a \\u escape");
                        }
                        if (0xD800..=0xDBFF).contains(&n) {
                            if b.get(i) != Some(&b'\\') || b.get(i + 1) != Some(&b'u') {
                                return err(i, "unexpected end of a \\u surrogate pair");
                            }
                            let n2 = hex4(b, i + 2)?;
                            i += 6;
                            if !(0xDC00..=0xDFFF).contains(&n2) {
                                return err(i, "lone surrogate in a \\u escape");
                            }
                            let code = ((u32::from(n - 0xD800) << 10) | u32::from(n2 - 0xDC00)) + 0x1_0000;
                            char::from_u32(code).unwrap_or('\u{fffd}')
                        } else {
                            char::from_u32(u32::from(n)).unwrap_or('\u{fffd}')
                        }
                    }
                    _ => return err(i - 1, "invalid escape"),
                };
                out(ch);
            }
            0x00..=0x1f => return err(i, "control character in a string"),
            _ => {
                // The payload is UTF-8 (checked first): decode one character for `out`.
                let len = match c {
                    0x00..=0x7f => 1,
                    0xc0..=0xdf => 2,
                    0xe0..=0xef => 3,
                    _ => 4,
                };
                let s = core::str::from_utf8(&b[i..(i + len).min(b.len())]).ok().and_then(|s| s.chars().next());
                out(s.unwrap_or('\u{fffd}'));
                i += len;
            }
        }
    }
}

fn literal(b: &[u8], i: usize, word: &[u8]) -> Result<usize, SyntaxError> {
    if b.len() >= i + word.len() && &b[i..i + word.len()] == word { Ok(i + word.len()) } else { err(i, "expected a value") }
}

/// Checks a scalar or opens a container at `b[i]`; returns the index after the scalar (or the
/// opening bracket) and, for a container, whether it is an object.
fn value_start(b: &[u8], i: usize) -> Result<(usize, Option<bool>), SyntaxError> {
    match b.get(i) {
        Some(b'{') => Ok((i + 1, Some(true))),
        Some(b'[') => Ok((i + 1, Some(false))),
        Some(b'"') => Ok((string(b, i, &mut |_| {})?, None)),
        Some(b't') => Ok((literal(b, i, b"true")?, None)),
        Some(b'f') => Ok((literal(b, i, b"false")?, None)),
        Some(b'n') => Ok((literal(b, i, b"null")?, None)),
        Some(b'-' | b'0'..=b'9') => Ok((number(b, i)?.1, None)),
        Some(_) => err(i, "expected a value"),
        None => err(i, "EOF while parsing a value"),
    }
}

/// Reads `"key" :` at `b[i]` (after whitespace); returns the index after the colon.
fn key(b: &[u8], i: usize) -> Result<usize, SyntaxError> {
    let i = skip_ws(b, i);
    if b.get(i) != Some(&b'"') {
        return err(i, "expected a key");
    }
    let i = skip_ws(b, string(b, i, &mut |_| {})?);
    if b.get(i) != Some(&b':') {
        return err(i, "expected `:`");
    }
    Ok(i + 1)
}

/// Checks that `b` is one JSON value (and whitespace) as serde_json accepts it: its grammar,
/// escapes, surrogate pairs, control characters, number range and nesting limit. `b` must be
/// UTF-8 already.
pub fn check(b: &[u8]) -> Result<(), SyntaxError> {
    // One bit per open container (1: object), the innermost lowest.
    let (mut stack, mut depth) = (0u128, 0u32);
    let mut i = 0;
    loop {
        // A value.
        i = skip_ws(b, i);
        let (next, container) = value_start(b, i)?;
        i = next;
        if let Some(object) = container {
            depth += 1;
            if depth >= MAX_DEPTH {
                return err(i - 1, "recursion limit exceeded");
            }
            stack = stack << 1 | u128::from(object);
            let j = skip_ws(b, i);
            let close = if object { b'}' } else { b']' };
            if b.get(j) != Some(&close) {
                if object {
                    i = key(b, i)?;
                }
                continue;
            }
            i = j + 1;
            depth -= 1;
            stack >>= 1;
        }
        // After a value: a comma, the end of its container, or the end of the document.
        loop {
            i = skip_ws(b, i);
            if depth == 0 {
                return if i == b.len() { Ok(()) } else { err(i, "trailing characters") };
            }
            let object = stack & 1 == 1;
            match (b.get(i), object) {
                (Some(b','), _) => {
                    i += 1;
                    if object {
                        i = key(b, i)?;
                    }
                    break;
                }
                (Some(b'}'), true) | (Some(b']'), false) => {
                    i += 1;
                    depth -= 1;
                    stack >>= 1;
                }
                (None, _) => return err(i, "EOF while parsing a container"),
                _ => return err(i, "expected `,` or the end of the container"),
            }
        }
    }
}

/// The end of the value at `b[i]` in a document [`check`] accepted.
pub(crate) fn skip(b: &[u8], i: usize) -> usize {
    match b[i] {
        b'"' => string(b, i, &mut |_| {}).unwrap_or(b.len()),
        b'{' | b'[' => {
            let (mut depth, mut j) = (0usize, i);
            while j < b.len() {
                match b[j] {
                    b'"' => {
                        j = string(b, j, &mut |_| {}).unwrap_or(b.len());
                        continue;
                    }
                    b'{' | b'[' => depth += 1,
                    b'}' | b']' => {
                        depth -= 1;
                        if depth == 0 {
                            return j + 1;
                        }
                    }
                    _ => {}
                }
                j += 1;
            }
            j
        }
        _ => {
            let mut j = i;
            while j < b.len() && !matches!(b[j], b',' | b'}' | b']') && !is_ws(b[j]) {
                j += 1;
            }
            j
        }
    }
}

/// A member of the top-level object: its key, decoded (at most 16 bytes; a longer key is
/// named by `None`), and the span of its value.
pub(crate) struct Member<'a> {
    pub key: Option<([u8; 16], usize)>,
    pub value: &'a [u8],
}

impl Member<'_> {
    pub fn key_is(&self, name: &str) -> bool {
        self.key.as_ref().is_some_and(|(k, n)| &k[..*n] == name.as_bytes())
    }
}

/// The members of a checked document's top-level object, in document order (`None` if the
/// document is not an object).
pub(crate) fn members(b: &[u8]) -> Option<impl Iterator<Item = Member<'_>>> {
    let start = skip_ws(b, 0);
    if b.get(start) != Some(&b'{') {
        return None;
    }
    let mut i = start + 1;
    let mut done = b.get(skip_ws(b, i)) == Some(&b'}');
    Some(core::iter::from_fn(move || {
        if done {
            return None;
        }
        i = skip_ws(b, i);
        let (mut buf, mut n, mut fits) = ([0u8; 16], 0usize, true);
        let end = string(b, i, &mut |c| {
            let mut enc = [0u8; 4];
            let s = c.encode_utf8(&mut enc).as_bytes();
            if n + s.len() <= buf.len() {
                buf[n..n + s.len()].copy_from_slice(s);
                n += s.len();
            } else {
                fits = false;
            }
        })
        .unwrap_or(b.len());
        let v = skip_ws(b, skip_ws(b, end) + 1);
        let v_end = skip(b, v);
        i = skip_ws(b, v_end);
        done = b.get(i) != Some(&b',');
        i += 1;
        Some(Member { key: fits.then_some((buf, n)), value: &b[v..v_end] })
    }))
}

/// The elements of a checked array value (`None` if it is not an array).
pub(crate) fn elements(v: &[u8]) -> Option<impl Iterator<Item = &[u8]>> {
    if v.first() != Some(&b'[') {
        return None;
    }
    let mut i = 1;
    let mut done = v.get(skip_ws(v, i)) == Some(&b']');
    Some(core::iter::from_fn(move || {
        if done {
            return None;
        }
        let s = skip_ws(v, i);
        let e = skip(v, s);
        i = skip_ws(v, e);
        done = v.get(i) != Some(&b',');
        i += 1;
        Some(&v[s..e])
    }))
}

/// The number a value span holds, if it is one.
pub(crate) fn as_number(v: &[u8]) -> Option<Num> {
    match v.first() {
        Some(b'-' | b'0'..=b'9') => number(v, 0).ok().map(|(n, _)| n),
        _ => None,
    }
}
