//! Numbers as written: finite, and chosen so that the reader maps them exactly back.

use crate::bpx::invalid;
use crate::params::ParamError;
use serde_json::Value;

/// `v` as a JSON number, refused if not finite.
pub(super) fn num(v: f64, field: &str) -> Result<Value, ParamError> {
    if v.is_finite() {
        Ok(Value::from(v))
    } else {
        Err(invalid(
            field,
            format!("is {v}, which BPX (JSON) cannot hold"),
        ))
    }
}

/// The next float above a positive finite `x`, and below it.
fn neighbours(x: f64) -> (f64, f64) {
    let bits = x.to_bits();
    (f64::from_bits(bits + 1), f64::from_bits(bits - 1))
}

/// A value near `guess` that `forward` maps exactly onto `target` (the reader's conversion
/// of what is written), searched over 64 floats either side; `guess` if there is none.
pub(super) fn preimage(target: f64, guess: f64, forward: impl Fn(f64) -> f64) -> f64 {
    if !(guess > 0.0 && guess.is_finite()) || forward(guess) == target {
        return guess;
    }
    let (mut up, mut down) = (guess, guess);
    for _ in 0..64 {
        up = neighbours(up).0;
        if forward(up) == target {
            return up;
        }
        if down > f64::MIN_POSITIVE {
            down = neighbours(down).1;
            if forward(down) == target {
                return down;
            }
        }
    }
    guess
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn preimage_finds_an_exact_inverse() {
        let eps: f64 = 0.24;
        let b = 1.8;
        let t = preimage(b, eps.powf(b), |t| t.ln() / eps.ln());
        assert_eq!(t.ln() / eps.ln(), b);
    }
}
