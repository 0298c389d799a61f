//! The flags of a side's MCAP recording (`master`, `slave`, and passed on by `teleop run`
//! and `teleop soak`): chunk compression and when a new piece starts.

use super::tape::TapeOptions;
use crate::mcap::Compression;

/// `[--mcap-compression zstd|lz4|none] [--max-file-size BYTES] [--max-file-duration SECONDS]`.
#[derive(Debug, Clone, Default, PartialEq, clap::Args)]
pub struct RecordArgs {
    /// How trace.mcap's chunks are compressed: `zstd` (MCAP's `zstd`, a Zstandard frame),
    /// `lz4` (MCAP's `lz4`, the LZ4 frame format) or `none`.
    #[arg(long, value_enum, value_name = "KIND", default_value_t = Compression::Zstd)]
    pub mcap_compression: Compression,
    /// Split the side's MCAP recording by size: a new piece (trace.2.mcap, trace.3.mcap,
    /// ...) starts before the first step at which the current one holds BYTES (a number
    /// with an optional K, M or G: 1024, 1024^2, 1024^3; at least 64K).
    #[arg(long, value_name = "BYTES", value_parser = parse_bytes)]
    pub max_file_size: Option<u64>,
    /// Split the side's MCAP recording by time: a new piece starts before the first step
    /// SECONDS of run time or more after the current piece's first step.
    #[arg(long, value_name = "SECONDS", value_parser = parse_seconds)]
    pub max_file_duration: Option<f64>,
}

/// The smallest `--max-file-size`: a piece must hold more than what it begins with.
pub const MIN_FILE_BYTES: u64 = 64 * 1024;

impl RecordArgs {
    /// The writer's options.
    pub fn options(&self) -> TapeOptions {
        TapeOptions {
            compression: self.mcap_compression,
            max_bytes: self.max_file_size,
            max_duration_ns: self.max_file_duration.map(|s| (s * 1e9).round() as i64),
        }
    }

    /// The same flags on another process's command line.
    pub fn flags(&self) -> Vec<String> {
        use clap::ValueEnum;
        let mut out = Vec::new();
        if self.mcap_compression != Compression::default() {
            let name = self.mcap_compression.to_possible_value().map(|v| v.get_name().to_string());
            out.extend(["--mcap-compression".to_string(), name.unwrap_or_default()]);
        }
        if let Some(bytes) = self.max_file_size {
            out.extend(["--max-file-size".to_string(), bytes.to_string()]);
        }
        if let Some(s) = self.max_file_duration {
            out.extend(["--max-file-duration".to_string(), s.to_string()]);
        }
        out
    }
}

/// Parses a size: digits with an optional `K`, `M` or `G` (powers of 1024), at least
/// [`MIN_FILE_BYTES`].
pub fn parse_bytes(text: &str) -> Result<u64, String> {
    let (digits, unit) = match text.trim().char_indices().last() {
        Some((i, c)) if c.is_ascii_alphabetic() => (&text.trim()[..i], c.to_ascii_uppercase()),
        _ => (text.trim(), ' '),
    };
    let scale: u64 = match unit {
        ' ' => 1,
        'K' => 1 << 10,
        'M' => 1 << 20,
        'G' => 1 << 30,
        _ => return Err(format!("`{text}`: a size is a number of bytes with an optional K, M or G, e.g. 100M")),
    };
    let n: u64 = digits
        .parse()
        .map_err(|_| format!("`{text}`: a size is a number of bytes with an optional K, M or G, e.g. 100M"))?;
    let bytes = n.checked_mul(scale).ok_or_else(|| format!("`{text}`: too large"))?;
    if bytes < MIN_FILE_BYTES {
        return Err(format!("`{text}`: at least 64K ({MIN_FILE_BYTES} bytes)"));
    }
    Ok(bytes)
}

/// Parses a positive, finite number of seconds.
fn parse_seconds(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(s) if s.is_finite() && s > 0.0 => Ok(s),
        _ => Err(format!("`{text}`: a positive number of seconds")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_take_k_m_g_and_bad_ones_say_why() {
        assert_eq!(parse_bytes("65536"), Ok(65536));
        assert_eq!(parse_bytes("100M"), Ok(100 << 20));
        assert_eq!(parse_bytes("1g"), Ok(1 << 30));
        assert_eq!(parse_bytes("64K"), Ok(64 << 10));
        assert!(parse_bytes("1000").unwrap_err().contains("at least 64K"));
        assert!(parse_bytes("12X").unwrap_err().contains("e.g. 100M"));
        assert!(parse_bytes("M").unwrap_err().contains("e.g. 100M"));
        assert!(parse_bytes("99999999999G").unwrap_err().contains("too large"));
        assert!(parse_seconds("0").is_err() && parse_seconds("nan").is_err() && parse_seconds("-1").is_err());
        assert_eq!(parse_seconds("0.5"), Ok(0.5));
    }

    #[test]
    fn flags_pass_the_same_options_on() {
        use clap::Parser;
        #[derive(Debug, clap::Parser)]
        struct Cli {
            #[command(flatten)]
            record: RecordArgs,
        }
        let given = ["x", "--mcap-compression", "none", "--max-file-size", "1M", "--max-file-duration", "2.5"];
        let args = Cli::parse_from(given).record;
        assert_eq!(args.options().max_duration_ns, Some(2_500_000_000));
        let again = Cli::parse_from(std::iter::once("x".to_string()).chain(args.flags())).record;
        assert_eq!(again, args);
        assert!(RecordArgs::default().flags().is_empty());
        assert_eq!(RecordArgs::default().mcap_compression, Compression::Zstd, "Default is clap's default");
    }
}
