//! Numbers in the files' form: an `f64` as Rust's `Display` writes it (the shortest
//! digits that read back to the same value, never an exponent, `NaN`, `inf`, `-0`), at
//! about three times `Display`'s speed. The `zmij` crate finds the shortest digits; a
//! value whose exact decimal expansion is short enough for two shortest candidates to tie
//! (an integer, a few-bit fraction) goes to `Display` itself, which breaks ties otherwise.

use std::fmt::Write as _;

/// Calls `f` with `v` in `Display` form, built without allocating unless it is longer
/// than 64 bytes (a number below 1e-40 or above 1e64).
pub fn with_plain<R>(v: f64, f: impl FnOnce(&str) -> R) -> R {
    let mut small = Small { bytes: [0; 64], len: 0 };
    if !v.is_finite() || may_tie(v) {
        return match write!(small, "{v}") {
            Ok(()) => f(small.as_str()),
            Err(_) => f(&v.to_string()),
        };
    }
    let mut buf = zmij::Buffer::new();
    let s = buf.format_finite(v);
    // An exponent is at most `e-324`: look for it only there.
    let tail = s.len().saturating_sub(5);
    let Some(e) = s.as_bytes()[tail..].iter().position(|&c| c == b'e').map(|i| tail + i) else {
        // zmij writes `[-]ddd.ddd` for exponents -5..16: `Display`'s form already (an
        // integer, which would end in `.0`, went to `Display`).
        return f(s);
    };
    // `[-]d[.ddd]e[+-]x`: the digits, with the point moved `x` places.
    let (mant, exp) = (&s[..e], s[e + 1..].parse::<i32>().unwrap_or(0));
    let neg = mant.starts_with('-');
    let mut digits = [0u8; 20];
    let mut n = 0;
    for c in mant.bytes().filter(u8::is_ascii_digit) {
        digits[n] = c;
        n += 1;
    }
    // ASCII digits.
    let d = std::str::from_utf8(&digits[..n]).unwrap_or_default();
    // The value is 0.d1d2...dn x 10^point.
    let point = 1 + exp;
    let mut text = String::new();
    let out: &mut dyn std::fmt::Write =
        if (point.unsigned_abs() as usize) + n + 3 <= small.bytes.len() { &mut small } else { &mut text };
    let zeros = |out: &mut dyn std::fmt::Write, k: usize| (0..k).try_for_each(|_| out.write_char('0'));
    let _ = (|| -> std::fmt::Result {
        if neg {
            out.write_char('-')?;
        }
        if point <= 0 {
            out.write_str("0.")?;
            zeros(out, point.unsigned_abs() as usize)?;
            out.write_str(d)
        } else if point as usize >= n {
            out.write_str(d)?;
            zeros(out, point as usize - n)
        } else {
            out.write_str(&d[..point as usize])?;
            out.write_char('.')?;
            out.write_str(&d[point as usize..])
        }
    })();
    if text.is_empty() {
        f(small.as_str())
    } else {
        f(&text)
    }
}

/// A short text on the stack.
struct Small {
    bytes: [u8; 64],
    len: usize,
}

impl Small {
    fn as_str(&self) -> &str {
        // Only whole `str`s are ever written.
        std::str::from_utf8(&self.bytes[..self.len]).unwrap_or_default()
    }
}

impl std::fmt::Write for Small {
    fn write_str(&mut self, s: &str) -> std::fmt::Result {
        let end = self.len + s.len();
        if end > self.bytes.len() {
            return Err(std::fmt::Error);
        }
        self.bytes[self.len..end].copy_from_slice(s.as_bytes());
        self.len = end;
        Ok(())
    }
}

/// Whether two shortest decimal forms of the finite `v` could be equally near it: only
/// if its exact expansion is short, `m 5^k` (m odd, `k` places after the point) of at
/// most 18 digits, so `k < 26`; zero and integers included.
fn may_tie(v: f64) -> bool {
    let bits = v.to_bits();
    let biased = ((bits >> 52) & 0x7ff) as i32;
    let fraction = bits & ((1 << 52) - 1);
    let m = if biased == 0 { fraction } else { fraction | (1 << 52) };
    m == 0 || biased.max(1) - 1075 + m.trailing_zeros() as i32 >= -27
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn plain(v: f64) -> String {
        with_plain(v, str::to_string)
    }

    fn same(v: f64) -> Result<(), TestCaseError> {
        prop_assert_eq!(plain(v), v.to_string(), "{:e}", v);
        Ok(())
    }

    #[test]
    fn edges_read_as_display_writes_them() {
        for v in [
            0.0,
            -0.0,
            1.0,
            -1.0,
            0.1,
            1e-5,
            1e-6,
            1e-7,
            1.5e-7,
            0.001,
            1e15,
            1e16,
            1.5e16,
            1e17,
            123456.789,
            5e-324,
            -5e-324,
            f64::MIN_POSITIVE,
            f64::MAX,
            f64::MIN,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            // Ties, where a shortest-digits search and `Display` pick different digits.
            730_048_651_755_878.0 + 0.25,
            0.125,
        ] {
            same(v).unwrap();
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(20_000))]
        #[test]
        fn any_bits_read_as_display_writes_them(bits in any::<u64>()) {
            same(f64::from_bits(bits))?;
        }

        #[test]
        fn values_of_every_scale_and_few_bits_read_as_display_writes_them(
            m in any::<u64>(), scale in -30i32..30, keep in 1u32..64,
        ) {
            // Few significant bits make the exact expansion short: the ties.
            let m = (m >> (64 - keep)) as f64;
            same(m * 2f64.powi(scale))?;
            same(m * 10f64.powi(scale))?;
        }
    }
}
