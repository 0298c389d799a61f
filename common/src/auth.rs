//! Message authentication: a code on every message a run's processes exchange, under a
//! key they share, so that a receiver can tell the run's own messages from anyone
//! else's before it reads them. The code is HMAC-SHA256 truncated to
//! [`TAG_BYTES`], carried in the Zenoh attachment (the payload stays the wire message of
//! [`crate::wire`], byte for byte) as [`ATTACHMENT_BYTES`] bytes: the version
//! [`ATTACHMENT_VERSION`], then the tag. What it covers is the *scope* (a string that
//! names the run and the channel: `teleop/<run>/m2s` for both hops of a direction, the
//! key expression itself for the others) and the payload:
//!
//! `tag = HMAC-SHA256(key, [ATTACHMENT_VERSION] || u32 LE scope length || scope || payload)[..16]`
//!
//! so a code copied onto another direction, another key or another run's keys fails. A
//! code does not say when a message was sent: a genuine message put again within its
//! scope carries a valid code (the receivers' freshness checks judge it).
//!
//! [`MacKey`] is the key with HMAC's key schedule done once; [`Seal`] is one scope's
//! signer and checker, off when no key is configured; [`key_file_text`] and
//! [`MacKey::parse`] are the key file's format (64 hex digits, or 32 raw bytes).

use hmac::{Hmac, Mac};
use sha2::Sha256;
use std::sync::Arc;

/// Bytes of a key.
pub const KEY_BYTES: usize = 32;
/// Hex digits of a key in a key file.
pub const HEX_DIGITS: usize = 2 * KEY_BYTES;
/// Bytes of a tag: the first half of the HMAC-SHA256 output.
pub const TAG_BYTES: usize = 16;
/// The first byte of an attachment, and of the authenticated bytes.
pub const ATTACHMENT_VERSION: u8 = 1;
/// Bytes of an attachment: the version, then the tag.
pub const ATTACHMENT_BYTES: usize = 1 + TAG_BYTES;

/// A run's key, ready to compute codes (HMAC's inner and outer states precomputed).
#[derive(Clone)]
pub struct MacKey {
    prepared: Hmac<Sha256>,
}

impl std::fmt::Debug for MacKey {
    /// Never the key itself.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("MacKey(..)")
    }
}

/// Why a key file was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum KeyError {
    #[error("expected {HEX_DIGITS} hex digits (or {KEY_BYTES} raw bytes), got {0} bytes that are neither")]
    Length(usize),
    #[error("`{0}` is not a hex digit (the key is {HEX_DIGITS} hex digits)")]
    NotHex(char),
}

/// Why a message's code was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum Refusal {
    #[error("no attachment")]
    Missing,
    #[error("an attachment of another length or version")]
    Malformed,
    #[error("a code that does not match")]
    Mismatch,
}

impl MacKey {
    pub fn new(key: &[u8; KEY_BYTES]) -> Self {
        Self { prepared: Hmac::<Sha256>::new_from_slice(key).expect("HMAC takes a key of any length") }
    }

    /// The key of a key file's contents: [`KEY_BYTES`] bytes as hex digits (either
    /// case), with any white space around them, or exactly [`KEY_BYTES`] raw bytes.
    pub fn parse(file: &[u8]) -> Result<Self, KeyError> {
        let text = std::str::from_utf8(file).map(str::trim);
        let key = match text {
            Ok(t) if t.len() == HEX_DIGITS => {
                if let Some(c) = t.chars().find(|c| !c.is_ascii_hexdigit()) {
                    return Err(KeyError::NotHex(c));
                }
                let digit = |b: u8| (b as char).to_digit(16).unwrap_or(0) as u8;
                let mut key = [0u8; KEY_BYTES];
                for (byte, pair) in key.iter_mut().zip(t.as_bytes().chunks(2)) {
                    *byte = digit(pair[0]) * 16 + digit(pair[1]);
                }
                key
            }
            _ => file.try_into().map_err(|_| KeyError::Length(file.len()))?,
        };
        Ok(Self::new(&key))
    }

    /// HMAC's state after the authenticated bytes of `payload` in `scope`.
    fn mac(&self, scope: &str, payload: &[u8]) -> Hmac<Sha256> {
        let mut mac = self.prepared.clone();
        mac.update(&[ATTACHMENT_VERSION]);
        mac.update(&(scope.len() as u32).to_le_bytes());
        mac.update(scope.as_bytes());
        mac.update(payload);
        mac
    }

    /// The attachment that authenticates `payload` in `scope`.
    pub fn sign(&self, scope: &str, payload: &[u8]) -> [u8; ATTACHMENT_BYTES] {
        let mut out = [0u8; ATTACHMENT_BYTES];
        out[0] = ATTACHMENT_VERSION;
        out[1..].copy_from_slice(&self.mac(scope, payload).finalize().into_bytes()[..TAG_BYTES]);
        out
    }

    /// Whether `attachment` authenticates `payload` in `scope` (compared in constant
    /// time).
    pub fn verify(&self, scope: &str, payload: &[u8], attachment: Option<&[u8]>) -> Result<(), Refusal> {
        let a = attachment.ok_or(Refusal::Missing)?;
        if a.len() != ATTACHMENT_BYTES || a[0] != ATTACHMENT_VERSION {
            return Err(Refusal::Malformed);
        }
        self.mac(scope, payload).verify_truncated_left(&a[1..]).map_err(|_| Refusal::Mismatch)
    }
}

/// A key file's text for `key`: its hex digits, lower case, and a newline.
pub fn key_file_text(key: &[u8; KEY_BYTES]) -> String {
    let mut s: String = key.iter().map(|b| format!("{b:02x}")).collect();
    s.push('\n');
    s
}

/// One scope's signer and checker: with a key it signs what is sent and admits only
/// what carries a valid code; off (no key) it signs nothing and admits everything.
#[derive(Debug, Clone)]
pub struct Seal {
    key: Option<Arc<MacKey>>,
    scope: Arc<str>,
}

impl Seal {
    pub fn new(key: Option<Arc<MacKey>>, scope: &str) -> Self {
        Self { key, scope: scope.into() }
    }

    /// No key: nothing signed, everything admitted.
    pub fn off() -> Self {
        Self::new(None, "")
    }

    pub fn is_on(&self) -> bool {
        self.key.is_some()
    }

    pub fn scope(&self) -> &str {
        &self.scope
    }

    /// The attachment to send with `payload` (none without a key).
    pub fn attachment(&self, payload: &[u8]) -> Option<[u8; ATTACHMENT_BYTES]> {
        self.key.as_ref().map(|k| k.sign(&self.scope, payload))
    }

    /// Whether `payload`, with `attachment`, may be read: always without a key.
    pub fn check(&self, payload: &[u8], attachment: Option<&[u8]>) -> Result<(), Refusal> {
        match &self.key {
            Some(k) => k.verify(&self.scope, payload, attachment),
            None => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The key 00 01 02 .. 1f.
    fn counting_key() -> [u8; KEY_BYTES] {
        std::array::from_fn(|i| i as u8)
    }

    #[test]
    fn the_tag_is_hmac_sha256_of_version_scope_and_payload_as_the_book_says() {
        // Computed independently with Python's hmac module:
        // k = bytes(range(32)); s = b"teleop/demo/m2s"; p = bytes([5, 0, 0, 0, 0, 9])
        // hmac.new(k, b"\x01" + len(s).to_bytes(4, "little") + s + p, "sha256").hexdigest()
        let key = MacKey::new(&counting_key());
        let a = key.sign("teleop/demo/m2s", &[5, 0, 0, 0, 0, 9]);
        let hex: String = a.iter().map(|b| format!("{b:02x}")).collect();
        assert_eq!(hex, "0174873be7244efc8008352583f925927b");
    }

    #[test]
    fn a_signed_message_verifies_and_every_alteration_fails() {
        let key = MacKey::new(&counting_key());
        let (scope, payload) = ("teleop/demo/m2s", b"a sample's bytes".to_vec());
        let a = key.sign(scope, &payload);
        assert_eq!(key.verify(scope, &payload, Some(&a)), Ok(()));
        // Missing, truncated, another version.
        assert_eq!(key.verify(scope, &payload, None), Err(Refusal::Missing));
        assert_eq!(key.verify(scope, &payload, Some(&a[..16])), Err(Refusal::Malformed));
        let mut v2 = a;
        v2[0] = 2;
        assert_eq!(key.verify(scope, &payload, Some(&v2)), Err(Refusal::Malformed));
        // Any flipped bit of the payload or of the tag.
        for i in 0..payload.len() * 8 {
            let mut p = payload.clone();
            p[i / 8] ^= 1 << (i % 8);
            assert_eq!(key.verify(scope, &p, Some(&a)), Err(Refusal::Mismatch), "payload bit {i}");
        }
        for i in 8..ATTACHMENT_BYTES * 8 {
            let mut t = a;
            t[i / 8] ^= 1 << (i % 8);
            assert_eq!(key.verify(scope, &payload, Some(&t)), Err(Refusal::Mismatch), "tag bit {i}");
        }
        // One byte more or less of the payload.
        assert_eq!(key.verify(scope, &payload[1..], Some(&a)), Err(Refusal::Mismatch));
        assert_eq!(key.verify(scope, &[&payload[..], &[0]].concat(), Some(&a)), Err(Refusal::Mismatch));
        // The other direction, another run, another key.
        assert_eq!(key.verify("teleop/demo/s2m", &payload, Some(&a)), Err(Refusal::Mismatch));
        assert_eq!(key.verify("teleop/demo2/m2s", &payload, Some(&a)), Err(Refusal::Mismatch));
        let mut other = counting_key();
        other[31] ^= 1;
        assert_eq!(MacKey::new(&other).verify(scope, &payload, Some(&a)), Err(Refusal::Mismatch));
    }

    #[test]
    fn the_scope_length_keeps_scope_and_payload_apart() {
        // Without the length, scope "ab" + payload "c" and scope "a" + payload "bc" would
        // be the same bytes.
        let key = MacKey::new(&counting_key());
        let a = key.sign("ab", b"c");
        assert_eq!(key.verify("a", b"bc", Some(&a)), Err(Refusal::Mismatch));
    }

    #[test]
    fn a_seal_without_a_key_signs_nothing_and_admits_everything() {
        let off = Seal::off();
        assert!(!off.is_on());
        assert_eq!(off.attachment(b"x"), None);
        assert_eq!(off.check(b"x", None), Ok(()));
        assert_eq!(off.check(b"x", Some(b"garbage")), Ok(()));
        let on = Seal::new(Some(Arc::new(MacKey::new(&counting_key()))), "teleop/demo/control");
        let a = on.attachment(b"x").expect("signed");
        assert_eq!(on.check(b"x", Some(&a)), Ok(()));
        assert_eq!(on.check(b"y", Some(&a)), Err(Refusal::Mismatch));
        assert_eq!(on.check(b"x", None), Err(Refusal::Missing));
    }

    #[test]
    fn key_files_in_hex_or_raw_and_what_is_refused() {
        let key = counting_key();
        let text = key_file_text(&key);
        assert_eq!(text, "000102030405060708090a0b0c0d0e0f101112131415161718191a1b1c1d1e1f\n");
        let reference = MacKey::new(&key).sign("s", b"p");
        for file in [
            text.clone().into_bytes(),
            text.to_uppercase().into_bytes(),
            format!("  {}\r\n", text.trim()).into_bytes(),
            key.to_vec(),
        ] {
            assert_eq!(MacKey::parse(&file).expect("a key").sign("s", b"p"), reference);
        }
        assert_eq!(MacKey::parse(b"0011").unwrap_err(), KeyError::Length(4));
        assert_eq!(MacKey::parse(&[0u8; 31]).unwrap_err(), KeyError::Length(31));
        let mut bad = text.into_bytes();
        bad[5] = b'g';
        assert_eq!(MacKey::parse(&bad).unwrap_err(), KeyError::NotHex('g'));
        // 62 digits and a two-byte character: 64 bytes, 63 characters.
        let wide = format!("{}é", &key_file_text(&key)[..62]);
        assert_eq!(MacKey::parse(wide.as_bytes()).unwrap_err(), KeyError::NotHex('é'));
        assert_eq!(
            KeyError::Length(3).to_string(),
            "expected 64 hex digits (or 32 raw bytes), got 3 bytes that are neither"
        );
        assert_eq!(format!("{:?}", MacKey::new(&key)), "MacKey(..)");
    }
}
