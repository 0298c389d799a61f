//! The MCAP topics of the typed rows (the book's guide, looking at a run): each row type lists
//! its topics once, in [`Topics::TOPICS`], each topic a schema name and its fields,
//! every field a CSV column of the row read by one accessor. From that one table come
//! the `ros2msg` schema text ([`Topic::schema_text`]), the CDR message ([`Topic::encode`])
//! and the check that every column is on some topic; a new column is a new line there.
//!
//! A field keeps its CSV column's name and its value unrounded, so a client finds in the
//! MCAP exactly what the CSV has. Messages are CDR (XCDR1, little-endian, the 4-byte
//! encapsulation header `00 01 00 00`), encoded and decoded by the `cdr` crate.

use super::{InboxRow, ReleaseRow, SideRow, TraceRow};
use serde::de::{DeserializeSeed, SeqAccess, Visitor};
use std::fmt;

/// The value of one field.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    F64(f64),
    I64(i64),
    U64(u64),
    U32(u32),
    Bool(bool),
    Str(String),
}

impl Value {
    /// The value as the CSV writes it (`Display`, flags as 0/1), for comparisons.
    pub fn csv_text(&self) -> String {
        match self {
            Value::F64(v) => v.to_string(),
            Value::I64(v) => v.to_string(),
            Value::U64(v) => v.to_string(),
            Value::U32(v) => v.to_string(),
            Value::Bool(v) => u8::from(*v).to_string(),
            Value::Str(v) => v.clone(),
        }
    }
}

/// How a field reads its value from a row; the variant is its `ros2msg` type.
#[derive(Debug)]
pub enum Get<R> {
    F64(fn(&R) -> f64),
    I64(fn(&R) -> i64),
    U64(fn(&R) -> u64),
    U32(fn(&R) -> u32),
    Bool(fn(&R) -> bool),
    Str(fn(&R) -> &str),
}

/// One field of a topic: its name (the CSV column's) and its accessor.
#[derive(Debug)]
pub struct Field<R: 'static> {
    pub name: &'static str,
    pub get: Get<R>,
}

/// The `ros2msg` type names, by the variant of [`Get`] / [`Value`].
const F64: &str = "float64";
const I64: &str = "int64";
const U64: &str = "uint64";
const U32: &str = "uint32";
const BOOL: &str = "bool";
const STR: &str = "string";

impl<R> Field<R> {
    fn ros_type(&self) -> &'static str {
        match self.get {
            Get::F64(_) => F64,
            Get::I64(_) => I64,
            Get::U64(_) => U64,
            Get::U32(_) => U32,
            Get::Bool(_) => BOOL,
            Get::Str(_) => STR,
        }
    }

    pub fn value(&self, row: &R) -> Value {
        match &self.get {
            Get::F64(f) => Value::F64(f(row)),
            Get::I64(f) => Value::I64(f(row)),
            Get::U64(f) => Value::U64(f(row)),
            Get::U32(f) => Value::U32(f(row)),
            Get::Bool(f) => Value::Bool(f(row)),
            Get::Str(f) => Value::Str(f(row).to_string()),
        }
    }
}

/// One topic of a row type: its name under the file's prefix (`master/plant`), its
/// schema's name (`teleop/msg/Plant`, the ROS 2 `package/msg/Type` form) and fields.
#[derive(Debug)]
pub struct Topic<R: 'static> {
    pub name: &'static str,
    pub schema: &'static str,
    pub fields: &'static [Field<R>],
}

impl<R> Topic<R> {
    /// The `ros2msg` schema: one `type name` line per field, in order.
    pub fn schema_text(&self) -> String {
        self.fields.iter().map(|f| format!("{} {}\n", f.ros_type(), f.name)).collect()
    }

    /// The CDR message of `row` on this topic, appended to `out`: the encapsulation
    /// header, then each field at its size's alignment from the end of the header
    /// (XCDR1), a string as its length with the NUL, its bytes and the NUL.
    pub fn encode(&self, row: &R, out: &mut Vec<u8>) {
        out.extend_from_slice(&[0, 1, 0, 0]);
        let body = out.len();
        // A primitive at its size's alignment from the end of the header.
        let put = |out: &mut Vec<u8>, bytes: &[u8]| {
            let n = bytes.len();
            out.resize(out.len() + (n - (out.len() - body) % n) % n, 0);
            out.extend_from_slice(bytes);
        };
        for f in self.fields {
            match &f.get {
                Get::F64(g) => put(out, &g(row).to_le_bytes()),
                Get::I64(g) => put(out, &g(row).to_le_bytes()),
                Get::U64(g) => put(out, &g(row).to_le_bytes()),
                Get::U32(g) => put(out, &g(row).to_le_bytes()),
                Get::Bool(g) => put(out, &[u8::from(g(row))]),
                Get::Str(g) => {
                    let text = g(row).as_bytes();
                    // A row's strings are names and words, far below 4 GiB.
                    put(out, &(text.len() as u32 + 1).to_le_bytes());
                    out.extend_from_slice(text);
                    out.push(0);
                }
            }
        }
    }
}

/// A row type recorded as MCAP: its topics and the time of a row.
pub trait Topics: Sized + 'static {
    const TOPICS: &'static [Topic<Self>];
    /// The row's log time: ns of run time (negative ones are logged at 0).
    fn log_time_ns(&self) -> i64;
    /// A name the row puts between the file's prefix and the topic's (the scheme of a
    /// simulation trace row), if any.
    fn group(&self) -> Option<&str> {
        None
    }
}

/// Seconds of a row's `t_s` back to its step's ns.
fn ns_of(t_s: f64) -> i64 {
    (t_s * 1e9).round() as i64
}

/// `topic!(Row, "name", "teleop/msg/Schema"; F64 x, Str verdict => |r: &Row| r.verdict.name())`:
/// a topic of `Row`, each field a CSV column read as `r.column` unless an accessor is given.
#[macro_export]
macro_rules! topic {
    ($row:ty, $name:literal, $schema:literal; $($kind:ident $field:ident $(=> $get:expr)?),* $(,)?) => {
        $crate::output::topics::Topic::<$row> {
            name: $name,
            schema: $schema,
            fields: &[$($crate::output::topics::Field::<$row> {
                name: stringify!($field),
                get: $crate::output::topics::Get::$kind($crate::topic!(@get $row, $field $(, $get)?)),
            }),*],
        }
    };
    (@get $row:ty, $field:ident) => { |r: &$row| r.$field };
    (@get $row:ty, $field:ident, $get:expr) => { $get };
}

impl Topics for TraceRow {
    const TOPICS: &'static [Topic<Self>] = &[
        topic!(TraceRow, "master/plant", "teleop/msg/MasterPlant"; F64 xm, F64 vm, F64 fh, F64 um),
        topic!(TraceRow, "slave/plant", "teleop/msg/SlavePlant"; F64 xs, F64 vs, F64 fe, F64 us),
        topic!(TraceRow, "target", "teleop/msg/Target"; F64 xm_r, F64 vm_r, F64 xs_r, F64 vs_r, F64 exm, F64 exs),
        topic!(TraceRow, "master/predictor", "teleop/msg/MasterCopy";
            F64 xmhat_m, F64 vmhat_m, F64 xshat_m, F64 vshat_m),
        topic!(TraceRow, "slave/predictor", "teleop/msg/SlaveCopy";
            F64 xmhat_s, F64 vmhat_s, F64 xshat_s, F64 vshat_s),
        topic!(TraceRow, "master/delay", "teleop/msg/MasterDelay"; F64 that_m_m2s_s, F64 that_m_s2m_s, F64 age_s2m_s),
        topic!(TraceRow, "slave/delay", "teleop/msg/SlaveDelay"; F64 that_s_m2s_s, F64 that_s_s2m_s, F64 age_m2s_s),
        topic!(TraceRow, "channel", "teleop/msg/Channel"; F64 delay_m2s_s, F64 delay_s2m_s),
        topic!(TraceRow, "master/energy", "teleop/msg/MasterEnergy";
            F64 port_v_m, F64 port_f_m, F64 power_m, F64 e_in_m, F64 e_out_m),
        topic!(TraceRow, "slave/energy", "teleop/msg/SlaveEnergy";
            F64 port_v_s, F64 port_f_s, F64 power_s, F64 e_in_s, F64 e_out_s),
        topic!(TraceRow, "channel/energy", "teleop/msg/ChannelEnergy"; F64 e_channel),
    ];
    fn log_time_ns(&self) -> i64 {
        ns_of(self.t_s)
    }
    fn group(&self) -> Option<&str> {
        Some(&self.scheme)
    }
}

impl Topics for SideRow {
    /// One topic, the CSV row: a side writes one message a joint a step, so that the
    /// messages, each indexed in the file, stay few.
    const TOPICS: &'static [Topic<Self>] = &[topic!(SideRow, "trace", "teleop/msg/SideTrace";
        F64 x, F64 v, F64 force, F64 u, F64 xmhat, F64 vmhat, F64 xshat, F64 vshat,
        F64 age_in_s, F64 that_m2s_s, F64 that_s2m_s, F64 measured_delay_s, F64 lateness_s, F64 compute_s,
        Bool safe, U32 epoch, F64 clock_offset_s, F64 clock_offset_err_s, F64 device_age_s, Bool device_fault,
        F64 port_v, F64 port_f, F64 power, F64 e_in, F64 e_out, U32 joint)];
    fn log_time_ns(&self) -> i64 {
        ns_of(self.t_s)
    }
}

impl Topics for InboxRow {
    const TOPICS: &'static [Topic<Self>] = &[topic!(InboxRow, "inbox", "teleop/msg/Inbox";
        I64 step, I64 recv_ns, Str kind => |r: &InboxRow| r.kind.as_str(), U64 seq, I64 stamp_ns,
        F64 x, F64 v, F64 force, I64 delay_in_ns, U32 sync_epoch, Bool sync_safe, Bool sync_confirmed,
        U32 sync_proposal, I64 sync_resume_ns, F64 sync_z1, F64 sync_z2, F64 sync_z3, F64 sync_z4, F64 sync_z5,
        F64 sync_z6, Str verdict => |r: &InboxRow| r.verdict.name(), I64 clock_err_ns, U32 joint)];
    fn log_time_ns(&self) -> i64 {
        self.recv_ns
    }
}

impl Topics for ReleaseRow {
    const TOPICS: &'static [Topic<Self>] = &[topic!(ReleaseRow, "releases", "teleop/msg/Release";
        Str run => |r: &ReleaseRow| r.run.as_str(), Str direction => |r: &ReleaseRow| r.direction.as_str(),
        U64 seq, I64 stamp_ns, I64 release_ns, I64 error_ns)];
    fn log_time_ns(&self) -> i64 {
        ns_of(self.t_s)
    }
}

/// A decoded message: each field's name and value, in the schema's order.
pub type Fields = Vec<(String, Value)>;

/// Why a message could not be decoded by its schema.
#[derive(Debug, thiserror::Error)]
pub enum DecodeError {
    #[error("schema line `{0}` is not `type name`")]
    SchemaLine(String),
    #[error("schema line `{line}`: unknown type `{ty}`")]
    UnknownType { line: String, ty: String },
    /// The first (up to) four bytes are not the little-endian encapsulation header.
    #[error("not a little-endian CDR message (header {0:02x?})")]
    Header(Vec<u8>),
    #[error("CDR: {0}")]
    Cdr(cdr::Error),
    /// More bytes after the last field than its alignment's padding.
    #[error("{0} bytes after the last field")]
    Trailing(usize),
}

/// Decodes a CDR message by its `ros2msg` schema text (the flat schemas written here:
/// one `type name` line per field, of the types above).
pub fn decode(schema_text: &str, data: &[u8]) -> Result<Fields, DecodeError> {
    let mut fields = Vec::new();
    for line in schema_text.lines().map(str::trim).filter(|l| !l.is_empty() && !l.starts_with('#')) {
        let mut words = line.split_whitespace();
        let (Some(ty), Some(name), None) = (words.next(), words.next(), words.next()) else {
            return Err(DecodeError::SchemaLine(line.to_string()));
        };
        let ty = [F64, I64, U64, U32, BOOL, STR]
            .into_iter()
            .find(|t| *t == ty)
            .ok_or_else(|| DecodeError::UnknownType { line: line.to_string(), ty: ty.to_string() })?;
        fields.push((ty, name.to_string()));
    }
    let Some(body) = data.strip_prefix(&[0, 1, 0, 0]) else {
        return Err(DecodeError::Header(data[..data.len().min(4)].to_vec()));
    };
    struct Seed<'a>(&'a [(&'static str, String)]);
    impl<'de> Visitor<'de> for Seed<'_> {
        type Value = Vec<Value>;
        fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
            write!(f, "{} fields", self.0.len())
        }
        fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Vec<Value>, A::Error> {
            let mut out = Vec::with_capacity(self.0.len());
            for (ty, name) in self.0 {
                let missing = || serde::de::Error::custom(format!("field `{name}` missing"));
                out.push(match *ty {
                    F64 => Value::F64(seq.next_element()?.ok_or_else(missing)?),
                    I64 => Value::I64(seq.next_element()?.ok_or_else(missing)?),
                    U64 => Value::U64(seq.next_element()?.ok_or_else(missing)?),
                    U32 => Value::U32(seq.next_element()?.ok_or_else(missing)?),
                    BOOL => Value::Bool(seq.next_element()?.ok_or_else(missing)?),
                    _ => Value::Str(seq.next_element()?.ok_or_else(missing)?),
                });
            }
            Ok(out)
        }
    }
    impl<'de> DeserializeSeed<'de> for Seed<'_> {
        type Value = Vec<Value>;
        fn deserialize<D: serde::Deserializer<'de>>(self, d: D) -> Result<Vec<Value>, D::Error> {
            let n = self.0.len();
            d.deserialize_tuple(n, self)
        }
    }
    let mut reader = body;
    let mut de = cdr::Deserializer::<_, _, cdr::LittleEndian>::new(&mut reader, cdr::Infinite);
    let values = Seed(&fields).deserialize(&mut de).map_err(DecodeError::Cdr)?;
    // The last field may be followed by padding only up to its alignment, never a field.
    if reader.len() >= 8 {
        return Err(DecodeError::Trailing(reader.len()));
    }
    Ok(fields.into_iter().map(|(_, n)| n).zip(values).collect())
}

/// The columns of `R` on none of its topics: empty for every row type (a test).
pub fn unrecorded_columns<R: Topics + super::Record>() -> Vec<&'static str> {
    let named: Vec<&str> = R::TOPICS.iter().flat_map(|t| t.fields.iter().map(|f| f.name)).collect();
    R::columns().iter().copied().filter(|c| !named.contains(c) && *c != "t_s" && *c != "scheme").collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_column_is_on_a_topic() {
        assert_eq!(unrecorded_columns::<TraceRow>(), Vec::<&str>::new());
        assert_eq!(unrecorded_columns::<SideRow>(), Vec::<&str>::new());
        assert_eq!(unrecorded_columns::<InboxRow>(), Vec::<&str>::new());
        assert_eq!(unrecorded_columns::<ReleaseRow>(), Vec::<&str>::new());
    }

    /// The bytes of a `SideTrace` message, derived by hand from XCDR1: the header, then
    /// each field at its size's alignment, counted from the end of the header: the first
    /// bool (1 byte) is followed by 3 bytes of padding to the uint32's alignment, the
    /// second by 7 to the next float64's; numbers are little-endian.
    #[test]
    fn cdr_bytes_are_xcdr1_little_endian() {
        let row = SideRow {
            x: 1.5,
            v: -0.25,
            force: f64::NAN,
            u: 1e-300,
            safe: true,
            epoch: 0x0102_0304,
            device_fault: true,
            joint: 7,
            ..SideRow::default()
        };
        let topic = &SideRow::TOPICS[0];
        let mut out = Vec::new();
        topic.encode(&row, &mut out);
        let mut want = vec![0, 1, 0, 0];
        for v in [1.5f64, -0.25, f64::NAN, 1e-300] {
            want.extend(v.to_le_bytes());
        }
        want.extend([0; 10 * 8]); // xmhat .. compute_s
        want.extend([1, 0, 0, 0, 4, 3, 2, 1]); // safe, padding, epoch
        want.extend([0; 3 * 8]); // clock_offset_s, clock_offset_err_s, device_age_s
        want.extend([1, 0, 0, 0, 0, 0, 0, 0]); // device_fault, padding
        want.extend([0; 5 * 8]); // port_v .. e_out
        want.extend(7u32.to_le_bytes()); // joint
        assert_eq!(out, want);
        assert!(topic.schema_text().starts_with("float64 x\nfloat64 v\n"), "{}", topic.schema_text());
        assert!(topic.schema_text().contains("\nbool safe\nuint32 epoch\n"), "{}", topic.schema_text());
    }

    /// The `cdr` crate's encoding of a topic's fields: the reference for [`Topic::encode`].
    fn cdr_crate_encode<R>(topic: &Topic<R>, row: &R) -> Vec<u8> {
        use serde::ser::{SerializeTuple, Serializer};
        struct Msg<'a, R: 'static>(&'a Topic<R>, &'a R);
        impl<R> serde::Serialize for Msg<'_, R> {
            fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
                let mut t = s.serialize_tuple(self.0.fields.len())?;
                for f in self.0.fields {
                    match &f.get {
                        Get::F64(g) => t.serialize_element(&g(self.1))?,
                        Get::I64(g) => t.serialize_element(&g(self.1))?,
                        Get::U64(g) => t.serialize_element(&g(self.1))?,
                        Get::U32(g) => t.serialize_element(&g(self.1))?,
                        Get::Bool(g) => t.serialize_element(&g(self.1))?,
                        Get::Str(g) => t.serialize_element(g(self.1))?,
                    }
                }
                t.end()
            }
        }
        cdr::serialize::<_, _, cdr::CdrLe>(&Msg(topic, row), cdr::Infinite).unwrap()
    }

    fn encodes_as_the_cdr_crate<R: Topics>(row: &R) -> Result<(), proptest::test_runner::TestCaseError> {
        for topic in R::TOPICS {
            let mut out = vec![9];
            topic.encode(row, &mut out);
            proptest::prop_assert_eq!(&out[1..], &cdr_crate_encode(topic, row)[..], "{}", topic.name);
        }
        Ok(())
    }

    proptest::proptest! {
        #[test]
        fn every_topic_encodes_as_the_cdr_crate_does(
            f in proptest::collection::vec(proptest::num::f64::ANY, 8),
            i in proptest::prelude::any::<(i64, u64, u32, bool, bool)>(),
            kind in "[a-z]{0,9}", run in "[a-z0-9-]{0,13}",
        ) {
            let side = SideRow { x: f[0], u: f[1], safe: i.3, epoch: i.2, device_age_s: f[2], device_fault: i.4,
                e_out: f[3], ..SideRow::default() };
            encodes_as_the_cdr_crate(&side)?;
            let mut inbox = InboxRow::of_force(i.0, i.0.wrapping_mul(3), i.1, &[f[4]], crate::gate::Verdict::Accepted).next().unwrap();
            inbox.kind = kind;
            inbox.sync_safe = i.3;
            inbox.sync_epoch = i.2;
            inbox.sync_z6 = f[5];
            encodes_as_the_cdr_crate(&inbox)?;
            let trace = TraceRow { xm: f[6], e_channel: f[7], ..TraceRow::default() };
            encodes_as_the_cdr_crate(&trace)?;
            let release = ReleaseRow { run, seq: i.1, stamp_ns: i.0, ..ReleaseRow::default() };
            encodes_as_the_cdr_crate(&release)?;
        }
    }

    #[test]
    fn decode_reads_back_every_type_and_names_what_is_wrong() {
        let row = InboxRow::of_force(7, 1234, 9, &[-2.5], crate::gate::Verdict::Accepted).next().unwrap();
        let topic = &InboxRow::TOPICS[0];
        let mut out = Vec::new();
        topic.encode(&row, &mut out);
        let fields = decode(&topic.schema_text(), &out).unwrap();
        let want: Fields = topic.fields.iter().map(|f| (f.name.to_string(), f.value(&row))).collect();
        assert_eq!(fields, want);
        assert_eq!(fields[2].1, Value::Str("force".into()));
        let error = |schema: &str, data: &[u8]| decode(schema, data).unwrap_err().to_string();
        assert_eq!(error("float64 x\n", &[0, 0, 0, 0, 1]), "not a little-endian CDR message (header [00, 00, 00, 00])");
        assert_eq!(error("float32 x\n", &out), "schema line `float32 x`: unknown type `float32`");
        assert_eq!(error("float64\n", &out), "schema line `float64` is not `type name`");
        assert!(error(&"float64 x\n".repeat(400), &out).starts_with("CDR: "));
        assert_eq!(
            error("float64 x\n", &[0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8]),
            "8 bytes after the last field"
        );
    }
}
