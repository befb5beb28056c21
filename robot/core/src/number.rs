//! JSON numbers as serde_json 1.0 reads them without `float_roundtrip` (the trainer's build):
//! an integer that fits is a `u64` (`i64` if negative), anything else an `f64` computed by one
//! multiplication or division by a power of ten, as serde_json does (not always correctly
//! rounded; the same result is what matters here), an infinite one an error.

use crate::syntax::{SyntaxError, err};
use crate::pow10::POW10;

/// A JSON number as serde_json's parser classifies it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Num {
    U64(u64),
    I64(i64),
    F64(f64),
}

impl Num {
    /// The `f32` serde deserializes from this number (`as` casts, like serde's primitive visitor).
    pub(crate) fn as_f32(self) -> f32 {
        match self {
            Num::U64(n) => n as f32,
            Num::I64(n) => n as f32,
            Num::F64(x) => x as f32,
        }
    }
}

/// serde_json's `f64_from_parts` without `float_roundtrip`: `significand × 10^exponent` by one
/// multiplication or division by a power of ten (so the same, occasionally not correctly
/// rounded, result); an infinite result is an error.
fn f64_from_parts(positive: bool, significand: u64, mut exponent: i32, at: usize) -> Result<f64, SyntaxError> {
    let mut f = significand as f64;
    loop {
        match POW10.get(exponent.unsigned_abs() as usize) {
            Some(&pow) => {
                if exponent >= 0 {
                    f *= pow;
                    if f.is_infinite() {
                        return err(at, "number out of range");
                    }
                } else {
                    f /= pow;
                }
                break;
            }
            None => {
                if f == 0.0 {
                    break;
                }
                if exponent >= 0 {
                    return err(at, "number out of range");
                }
                f /= 1e308;
                exponent += 308;
            }
        }
    }
    Ok(if positive { f } else { -f })
}

fn digit(b: &[u8], i: usize) -> Option<u8> {
    b.get(i).filter(|c| c.is_ascii_digit()).map(|c| c - b'0')
}

/// Parses the number at `b[i]` as serde_json does; returns it and the index after it.
pub(crate) fn number(b: &[u8], mut i: usize) -> Result<(Num, usize), SyntaxError> {
    let positive = b.get(i) != Some(&b'-');
    if !positive {
        i += 1;
    }
    let mut significand: u64 = match digit(b, i) {
        Some(0) => {
            i += 1;
            if digit(b, i).is_some() {
                return err(i, "invalid number");
            }
            0
        }
        Some(d) => {
            i += 1;
            u64::from(d)
        }
        None => return err(i, "invalid number"),
    };
    // Integer digits while they fit a u64; past that, serde_json ignores further digits and
    // counts them in the exponent.
    let mut exponent: i32 = 0;
    let mut overflowed = false;
    while let Some(d) = digit(b, i) {
        i += 1;
        if overflowed {
            exponent += 1;
        } else if let Some(n) = significand.checked_mul(10).and_then(|n| n.checked_add(u64::from(d))) {
            significand = n;
        } else {
            overflowed = true;
            exponent += 1;
        }
    }
    let mut float = overflowed;
    if b.get(i) == Some(&b'.') {
        float = true;
        i += 1;
        let start = i;
        // Fraction digits while they fit (even after the integer part overflowed, as serde_json
        // does); past that, the rest are ignored.
        let mut fraction_overflowed = false;
        while let Some(d) = digit(b, i) {
            i += 1;
            if !fraction_overflowed {
                match significand.checked_mul(10).and_then(|n| n.checked_add(u64::from(d))) {
                    Some(n) => {
                        significand = n;
                        exponent -= 1;
                    }
                    None => fraction_overflowed = true,
                }
            }
        }
        if i == start {
            return err(i, "invalid number");
        }
    }
    if matches!(b.get(i), Some(b'e' | b'E')) {
        float = true;
        i += 1;
        let positive_exp = match b.get(i) {
            Some(b'+') => {
                i += 1;
                true
            }
            Some(b'-') => {
                i += 1;
                false
            }
            _ => true,
        };
        let Some(first) = digit(b, i) else { return err(i, "invalid number") };
        i += 1;
        let mut exp = i32::from(first);
        let mut exp_overflow = false;
        while let Some(d) = digit(b, i) {
            i += 1;
            match exp.checked_mul(10).and_then(|e| e.checked_add(i32::from(d))) {
                Some(e) if !exp_overflow => exp = e,
                _ => exp_overflow = true,
            }
        }
        if exp_overflow {
            if significand != 0 && positive_exp {
                return err(i, "number out of range");
            }
            return Ok((Num::F64(if positive { 0.0 } else { -0.0 }), i));
        }
        exponent = if positive_exp { exponent.saturating_add(exp) } else { exponent.saturating_sub(exp) };
    }
    if float {
        return Ok((Num::F64(f64_from_parts(positive, significand, exponent, i)?), i));
    }
    if positive {
        return Ok((Num::U64(significand), i));
    }
    let neg = (significand as i64).wrapping_neg();
    // serde_json makes `-0` and integers below i64::MIN floats.
    Ok((if neg >= 0 { Num::F64(-(significand as f64)) } else { Num::I64(neg) }, i))
}

