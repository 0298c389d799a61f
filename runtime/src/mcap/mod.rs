//! MCAP files of the typed rows (docs/src/guide/looking.md): [`McapFile`] (`write`)
//! writes rows of any [`Topics`](common::output::Topics) type on their topics (`ros2msg`
//! schemas, CDR messages, log time = run time), the scenario and summaries as attachments
//! and metadata, in chunks (uncompressed, or one Zstandard or LZ4 frame each:
//! [`Compression`], `compress`) with message indexes and a full summary section
//! (its own writer of the MCAP records, spec version 0, faster than the `mcap` crate's
//! per-message path), and messages it is given encoded on channels declared raw;
//! [`JointStates`] (`joints`) writes a side's `sensor_msgs/msg/JointState` topic, every
//! joint of a step in one message; [`read`] (`read`) reads a file back with
//! the `mcap` crate (its zstd decoder) and our [`Lz4Frames`] decompressor, a torn one up to its last
//! complete chunk; [`pieces`] (`pieces`) finds a side's files in order and reads its
//! trace and inbox rows back from them.

mod compress;
mod joints;
pub mod pieces;
mod read;
mod records;
#[cfg(test)]
mod tests;
mod write;

pub use compress::{Compression, Lz4Frames, ZSTD_LEVEL};
pub use joints::{
    default_joint_name, fields as joint_state_fields, joint_names, JointStates, JointValue, JOINT_STATES,
    JOINT_STATE_SCHEMA,
};
pub use read::{messages, read, McapRead, TopicRead};
pub use write::{McapFile, RawChannel, CHUNK_BYTES};

/// What an MCAP file begins and ends with.
const MAGIC: &[u8] = b"\x89MCAP0\r\n";

/// Which files a run writes: `--trace csv|mcap|both`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum TraceFormat {
    Csv,
    Mcap,
    #[default]
    Both,
}

impl TraceFormat {
    pub fn csv(self) -> bool {
        self != TraceFormat::Mcap
    }
    pub fn mcap(self) -> bool {
        self != TraceFormat::Csv
    }
    pub fn name(self) -> &'static str {
        match self {
            TraceFormat::Csv => "csv",
            TraceFormat::Mcap => "mcap",
            TraceFormat::Both => "both",
        }
    }
}
