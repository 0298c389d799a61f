//! One record as one CSV line, written straight into a byte buffer by a serde
//! serializer: the csv crate's output for these flat records (fields joined by `,`, a
//! field quoted with `"` doubled only when it holds `,`, `"`, `\r` or `\n`, integers in
//! decimal, `None` empty), without its per-field machinery; a float in `Display` form
//! (the rows' own form, [`super::number`]) where the csv crate would write Ryu's.
//! [`RecordWriter`] and [`Record::line`] use it.
//!
//! [`RecordWriter`]: super::RecordWriter
//! [`Record::line`]: super::Record::line

use serde::ser::{self, Impossible, Serialize};
use std::fmt::Display;

/// Appends `row`'s fields to `out` as one line, without its newline.
pub fn append<R: Serialize>(row: &R, out: &mut Vec<u8>) -> Result<(), Error> {
    row.serialize(&mut Line { out, fields: 0 })
}

/// A record that is not a flat struct of numbers, flags and strings.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct Error(String);

impl ser::Error for Error {
    fn custom<T: Display>(msg: T) -> Self {
        Error(msg.to_string())
    }
}

struct Line<'a> {
    out: &'a mut Vec<u8>,
    fields: usize,
}

impl Line<'_> {
    /// The comma before every field but the first.
    fn next_field(&mut self) {
        if self.fields > 0 {
            self.out.push(b',');
        }
        self.fields += 1;
    }

    fn field(&mut self, text: &[u8]) -> Result<(), Error> {
        self.next_field();
        if text.iter().any(|&c| matches!(c, b',' | b'"' | b'\r' | b'\n')) {
            self.out.push(b'"');
            for &c in text {
                if c == b'"' {
                    self.out.push(b'"');
                }
                self.out.push(c);
            }
            self.out.push(b'"');
        } else {
            self.out.extend_from_slice(text);
        }
        Ok(())
    }

    fn integer(&mut self, v: impl Display) -> Result<(), Error> {
        use std::io::Write as _;
        let mut buf = [0u8; 40];
        let mut cursor = std::io::Cursor::new(&mut buf[..]);
        // An integer's decimal digits fit in 40 bytes.
        let _ = write!(cursor, "{v}");
        let n = cursor.position() as usize;
        self.field(&buf[..n])
    }

    fn unsupported(what: &str) -> Error {
        Error(format!("a record field cannot be {what}"))
    }
}

macro_rules! integers {
    ($($method:ident: $ty:ty),*) => {
        $(fn $method(self, v: $ty) -> Result<(), Error> {
            self.integer(v)
        })*
    };
}

impl<'a> ser::Serializer for &mut Line<'a> {
    type Ok = ();
    type Error = Error;
    type SerializeSeq = Impossible<(), Error>;
    type SerializeTuple = Impossible<(), Error>;
    type SerializeTupleStruct = Impossible<(), Error>;
    type SerializeTupleVariant = Impossible<(), Error>;
    type SerializeMap = Impossible<(), Error>;
    type SerializeStruct = Self;
    type SerializeStructVariant = Impossible<(), Error>;

    integers!(serialize_i8: i8, serialize_i16: i16, serialize_i32: i32, serialize_i64: i64, serialize_i128: i128,
        serialize_u8: u8, serialize_u16: u16, serialize_u32: u32, serialize_u64: u64, serialize_u128: u128);

    fn serialize_bool(self, v: bool) -> Result<(), Error> {
        self.field(if v { b"true" } else { b"false" })
    }
    fn serialize_f32(self, v: f32) -> Result<(), Error> {
        self.field(v.to_string().as_bytes())
    }
    fn serialize_f64(self, v: f64) -> Result<(), Error> {
        // A number holds nothing to quote.
        self.next_field();
        super::number::append_plain(v, self.out);
        Ok(())
    }
    fn serialize_char(self, v: char) -> Result<(), Error> {
        self.field(v.encode_utf8(&mut [0; 4]).as_bytes())
    }
    fn serialize_str(self, v: &str) -> Result<(), Error> {
        self.field(v.as_bytes())
    }
    fn serialize_bytes(self, v: &[u8]) -> Result<(), Error> {
        self.field(v)
    }
    fn serialize_none(self) -> Result<(), Error> {
        self.field(b"")
    }
    fn serialize_some<T: ?Sized + Serialize>(self, v: &T) -> Result<(), Error> {
        v.serialize(self)
    }
    fn serialize_unit(self) -> Result<(), Error> {
        self.field(b"")
    }
    fn serialize_unit_struct(self, _: &'static str) -> Result<(), Error> {
        self.field(b"")
    }
    fn serialize_unit_variant(self, _: &'static str, _: u32, variant: &'static str) -> Result<(), Error> {
        self.field(variant.as_bytes())
    }
    fn serialize_newtype_struct<T: ?Sized + Serialize>(self, _: &'static str, v: &T) -> Result<(), Error> {
        v.serialize(self)
    }
    fn serialize_newtype_variant<T: ?Sized + Serialize>(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
        _: &T,
    ) -> Result<(), Error> {
        Err(Line::unsupported("an enum with data"))
    }
    fn serialize_seq(self, _: Option<usize>) -> Result<Self::SerializeSeq, Error> {
        Err(Line::unsupported("a sequence"))
    }
    fn serialize_tuple(self, _: usize) -> Result<Self::SerializeTuple, Error> {
        Err(Line::unsupported("a tuple"))
    }
    fn serialize_tuple_struct(self, _: &'static str, _: usize) -> Result<Self::SerializeTupleStruct, Error> {
        Err(Line::unsupported("a tuple struct"))
    }
    fn serialize_tuple_variant(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
        _: usize,
    ) -> Result<Self::SerializeTupleVariant, Error> {
        Err(Line::unsupported("an enum with data"))
    }
    fn serialize_map(self, _: Option<usize>) -> Result<Self::SerializeMap, Error> {
        Err(Line::unsupported("a map"))
    }
    fn serialize_struct(self, _: &'static str, _: usize) -> Result<Self, Error> {
        if self.fields > 0 {
            return Err(Line::unsupported("a nested struct"));
        }
        Ok(self)
    }
    fn serialize_struct_variant(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
        _: usize,
    ) -> Result<Self::SerializeStructVariant, Error> {
        Err(Line::unsupported("an enum with data"))
    }
}

impl<'a> ser::SerializeStruct for &mut Line<'a> {
    type Ok = ();
    type Error = Error;
    fn serialize_field<T: ?Sized + Serialize>(&mut self, _: &'static str, v: &T) -> Result<(), Error> {
        v.serialize(&mut **self)
    }
    fn end(self) -> Result<(), Error> {
        Ok(())
    }
}
