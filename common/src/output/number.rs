//! Numbers in the files' form: an `f64` as Rust's `Display` writes it (the shortest
//! digits that read back to the same value, never an exponent, `NaN`, `inf`, `-0`),
//! appended to a line without `write!`'s formatting machinery. The `zmij` crate
//! finds the shortest digits; an integer is written as one; any other value whose exact
//! decimal expansion is short enough for two shortest candidates to tie (a few-bit
//! fraction) goes to `Display` itself, which breaks ties otherwise.

/// Appends `v` in `Display` form to `out`.
pub fn append_plain(v: f64, out: &mut Vec<u8>) {
    use std::io::Write as _;
    // Under 9e15 the cast is exact for an integer and truncates anything else (`fract`
    // would be a call to libm's `trunc`); NaN fails the comparison.
    let int = v as i64;
    if v.abs() < 9.0e15 && int as f64 == v && !(v == 0.0 && v.is_sign_negative()) {
        // An integer (zero the most common) as `Display` writes it, by the integer's
        // faster formatter. Writing to a `Vec` does not fail.
        let _ = write!(out, "{int}");
        return;
    }
    if !v.is_finite() || may_tie(v) {
        let _ = write!(out, "{v}");
        return;
    }
    let mut buf = zmij::Buffer::new();
    let s = buf.format_finite(v).as_bytes();
    // An exponent is at most `e-324`: look for it only there.
    let tail = s.len().saturating_sub(5);
    let Some(e) = s[tail..].iter().position(|&c| c == b'e').map(|i| tail + i) else {
        // zmij writes `[-]ddd.ddd` for exponents -5..16: `Display`'s form already (an
        // integer, which would end in `.0`, went to `Display`).
        out.extend_from_slice(s);
        return;
    };
    // `[-]d[.ddd]e[+-]x`: the digits, with the point moved `x` places.
    let (mant, exp) = (&s[..e], &s[e + 1..]);
    let exp = exp.iter().filter(|c| c.is_ascii_digit()).fold(0i32, |x, &c| 10 * x + i32::from(c - b'0'));
    let exp = if s[e + 1] == b'-' { -exp } else { exp };
    let mut digits = [0u8; 20];
    let mut n = 0;
    for &c in mant.iter().filter(|c| c.is_ascii_digit()) {
        digits[n] = c;
        n += 1;
    }
    let d = &digits[..n];
    // The value is 0.d1d2...dn x 10^point.
    let point = 1 + exp;
    if mant[0] == b'-' {
        out.push(b'-');
    }
    let zeros = |out: &mut Vec<u8>, k: usize| out.resize(out.len() + k, b'0');
    if point <= 0 {
        out.extend_from_slice(b"0.");
        zeros(out, point.unsigned_abs() as usize);
        out.extend_from_slice(d);
    } else if point as usize >= n {
        out.extend_from_slice(d);
        zeros(out, point as usize - n);
    } else {
        out.extend_from_slice(&d[..point as usize]);
        out.push(b'.');
        out.extend_from_slice(&d[point as usize..]);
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
        let mut out = b"x".to_vec();
        append_plain(v, &mut out);
        String::from_utf8(out[1..].to_vec()).unwrap()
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
