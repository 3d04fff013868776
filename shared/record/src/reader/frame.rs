//! Checks of MCAP record bodies against the bytes they really hold, before the `mcap` crate sees
//! them.
//!
//! Why: the `mcap` crate (0.26) reads every length prefix of a record (strings, maps, an
//! attachment's data, a chunk's compressed size) through `binrw`, which reserves the declared
//! length before it reads a byte — a flipped bit in a string length asks for up to 4 GiB, and an
//! attachment without its CRC bytes slices out of bounds. So every record we hand to
//! [`mcap::parse_record`] is first walked here field by field, each length checked against the
//! bytes left in the record; what passes can only make the crate allocate what the record holds.
//! Chunks get the same walk of their header plus the bounds of [`chunk_bounds`].

use mcap::records::op;

/// The largest uncompressed chunk we decompress. Our writer closes chunks at 1 MiB
/// ([`crate::writer::CHUNK_BYTES`]; a chunk exceeds it by at most one message, ≤ 1 KiB); other
/// writers default to about as much. 64 MiB leaves room for a writer with far larger chunks
/// and keeps what a forged size can make us allocate to that.
pub const MAX_CHUNK_UNCOMPRESSED_BYTES: u64 = 64 << 20;

/// The most bytes one byte of zstd data can expand to. A zstd block yields at most 128 KiB, and
/// the shortest block that yields anything is 4 bytes (a 3-byte block header and the repeated
/// byte of an RLE block): 131072 / 4.
pub const ZSTD_MAX_RATIO: u64 = (128 << 10) / 4;

/// The first bytes of a zstd frame.
const ZSTD_MAGIC: [u8; 4] = [0x28, 0xB5, 0x2F, 0xFD];

/// Opcode and 64-bit length in front of every record.
pub const RECORD_HEAD_BYTES: usize = 9;

/// A record body read field by field; every read is checked against what is left.
pub struct Fields<'a> {
    body: &'a [u8],
    at: usize,
}

impl<'a> Fields<'a> {
    pub fn new(body: &'a [u8]) -> Self {
        Self { body, at: 0 }
    }

    fn left(&self) -> usize {
        self.body.len() - self.at
    }

    fn take(&mut self, n: u64, field: &str) -> Result<&'a [u8], String> {
        if n > self.left() as u64 {
            return Err(format!(
                "field `{field}` at offset {} of the record needs {n} bytes, only {} are left",
                self.at,
                self.left()
            ));
        }
        let n = n as usize;
        let out = &self.body[self.at..self.at + n];
        self.at += n;
        Ok(out)
    }

    fn fixed<const N: usize>(&mut self, field: &str) -> Result<[u8; N], String> {
        let mut out = [0u8; N];
        out.copy_from_slice(self.take(N as u64, field)?);
        Ok(out)
    }

    pub fn u32(&mut self, field: &str) -> Result<u32, String> {
        self.fixed(field).map(u32::from_le_bytes)
    }

    pub fn u64(&mut self, field: &str) -> Result<u64, String> {
        self.fixed(field).map(u64::from_le_bytes)
    }

    pub fn skip(&mut self, n: u64, field: &str) -> Result<(), String> {
        self.take(n, field).map(|_| ())
    }

    /// A `uint32` length and that many bytes of UTF-8.
    pub fn string(&mut self, field: &str) -> Result<&'a str, String> {
        let len = self.u32(&format!("{field} length"))?;
        let bytes = self.take(u64::from(len), field)?;
        std::str::from_utf8(bytes).map_err(|_| {
            format!(
                "field `{field}` at offset {} of the record is not UTF-8",
                self.at - bytes.len()
            )
        })
    }

    /// A `uint32` byte length, then key/value strings filling exactly that many bytes.
    pub fn string_map(&mut self, field: &str) -> Result<(), String> {
        let len = self.u32(&format!("{field} length"))?;
        let start = self.at;
        let mut map = Fields::new(self.take(u64::from(len), field)?);
        while map.left() > 0 {
            map.string(&format!("{field} key"))
                .and_then(|_| map.string(&format!("{field} value")))
                .map_err(|e| format!("{e} (in the map `{field}` at offset {start})"))?;
        }
        Ok(())
    }
}

/// Check the body of a record of any kind the MCAP spec defines: every length inside it fits,
/// and its fields fill it exactly (as every writer of MCAP v0 writes them). A record that
/// claims more bytes than its kind holds is how a flipped bit in a length field shows when
/// the larger length still fits in the file: it would swallow the records after it. Opcodes
/// the spec does not define are refused too: our writer writes none.
pub fn check(opcode: u8, body: &[u8]) -> Result<(), String> {
    let mut f = Fields::new(body);
    match opcode {
        op::HEADER => {
            f.string("profile")?;
            f.string("library")?;
        }
        op::FOOTER => f.skip(20, "summary_start, summary_offset_start, summary_crc")?,
        op::SCHEMA => {
            f.skip(2, "id")?;
            f.string("name")?;
            f.string("encoding")?;
            let len = f.u32("data length")?;
            f.skip(u64::from(len), "data")?;
        }
        op::CHANNEL => {
            f.skip(4, "id, schema_id")?;
            f.string("topic")?;
            f.string("message_encoding")?;
            f.string_map("metadata")?;
        }
        op::MESSAGE => {
            f.skip(22, "channel_id, sequence, log_time, publish_time")?;
            f.at = body.len();
        }
        op::CHUNK => {
            chunk_header(body)?;
            f.at = body.len();
        }
        op::MESSAGE_INDEX => {
            f.skip(2, "channel_id")?;
            let len = f.u32("records length")?;
            if len % 16 != 0 {
                return Err(format!("records length {len} is not a multiple of 16"));
            }
            f.skip(u64::from(len), "records")?;
        }
        op::CHUNK_INDEX => {
            f.skip(32, "times, chunk_start_offset, chunk_length")?;
            let len = f.u32("message_index_offsets length")?;
            if len % 10 != 0 {
                return Err(format!(
                    "message_index_offsets length {len} is not a multiple of 10"
                ));
            }
            f.skip(u64::from(len), "message_index_offsets")?;
            f.skip(8, "message_index_length")?;
            f.string("compression")?;
            f.skip(16, "compressed_size, uncompressed_size")?;
        }
        op::ATTACHMENT => {
            f.skip(16, "log_time, create_time")?;
            f.string("name")?;
            f.string("media_type")?;
            let len = f.u64("data length")?;
            f.skip(len, "data")?;
            f.skip(4, "crc")?;
        }
        op::ATTACHMENT_INDEX => {
            f.skip(40, "offset, length, log_time, create_time, data_size")?;
            f.string("name")?;
            f.string("media_type")?;
        }
        op::STATISTICS => {
            f.skip(42, "counts, message_start_time, message_end_time")?;
            let len = f.u32("channel_message_counts length")?;
            if len % 10 != 0 {
                return Err(format!(
                    "channel_message_counts length {len} is not a multiple of 10"
                ));
            }
            f.skip(u64::from(len), "channel_message_counts")?;
        }
        op::METADATA => {
            f.string("name")?;
            f.string_map("metadata")?;
        }
        op::METADATA_INDEX => {
            f.skip(16, "offset, length")?;
            f.string("name")?;
        }
        op::SUMMARY_OFFSET => f.skip(17, "group_opcode, group_start, group_length")?,
        op::DATA_END => f.skip(4, "data_section_crc")?,
        other => return Err(format!("opcode 0x{other:02x} is not an MCAP record")),
    }
    if f.left() > 0 {
        return Err(format!(
            "{} bytes after its last field (at offset {})",
            f.left(),
            f.at
        ));
    }
    Ok(())
}

/// What a chunk's header says, checked against the record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChunkFrame {
    pub uncompressed_bytes: u64,
    pub compressed_bytes: u64,
    pub compression: String,
    /// Where the compressed data lies in the record's body.
    pub data: std::ops::Range<usize>,
}

/// Walk a chunk's header: the compression string and the compressed data fit in the record,
/// the compression is one we read, and the uncompressed size is possible ([`chunk_bounds`]).
pub fn chunk_header(body: &[u8]) -> Result<ChunkFrame, String> {
    let mut f = Fields::new(body);
    f.skip(16, "message_start_time, message_end_time")?;
    let uncompressed_bytes = f.u64("uncompressed_size")?;
    f.skip(4, "uncompressed_crc")?;
    let compression = f.string("compression")?.to_string();
    let compressed_bytes = f.u64("compressed_size")?;
    let start = f.at;
    f.skip(compressed_bytes, "records (compressed_size)")?;
    let frame = ChunkFrame {
        uncompressed_bytes,
        compressed_bytes,
        compression,
        data: start..f.at,
    };
    chunk_bounds(&frame)?;
    Ok(frame)
}

/// The uncompressed size a chunk may claim: at most [`MAX_CHUNK_UNCOMPRESSED_BYTES`], and at
/// most what its compressed bytes can expand to (equal to them when uncompressed).
pub fn chunk_bounds(frame: &ChunkFrame) -> Result<(), String> {
    let u = frame.uncompressed_bytes;
    let c = frame.compressed_bytes;
    let possible = match frame.compression.as_str() {
        "" => c,
        "zstd" => c.saturating_mul(ZSTD_MAX_RATIO),
        other => {
            return Err(format!(
                "chunk compression `{other}` is not supported (zstd or none)"
            ));
        }
    };
    if u > MAX_CHUNK_UNCOMPRESSED_BYTES {
        return Err(format!(
            "uncompressed_size = {u} bytes exceeds the limit of {MAX_CHUNK_UNCOMPRESSED_BYTES}"
        ));
    }
    if (frame.compression.is_empty() && u != c) || u > possible {
        return Err(format!(
            "uncompressed_size = {u} bytes is impossible for {c} bytes of `{}` data (at most {possible})",
            if frame.compression.is_empty() {
                "uncompressed"
            } else {
                frame.compression.as_str()
            }
        ));
    }
    Ok(())
}

/// Whether a record body is a zstd chunk: its header checks out and its data starts with the
/// zstd frame magic. Finds a chunk whose opcode byte was damaged; a body of another kind passes
/// only by holding a consistent chunk header and the 4 magic bytes at the place it points to.
pub fn is_zstd_chunk(body: &[u8]) -> bool {
    chunk_header(body)
        .is_ok_and(|c| c.compression == "zstd" && body[c.data].starts_with(&ZSTD_MAGIC))
}

/// A record's opcode and length at `at`, if the whole record lies inside `buf`.
pub fn framed(buf: &[u8], at: usize) -> Option<(u8, std::ops::Range<usize>)> {
    let head = buf.get(at..at.checked_add(RECORD_HEAD_BYTES)?)?;
    let mut len = [0u8; 8];
    len.copy_from_slice(&head[1..]);
    let len = u64::from_le_bytes(len);
    let start = at + RECORD_HEAD_BYTES;
    let end = (start as u64).checked_add(len)?;
    if end > buf.len() as u64 {
        return None;
    }
    Some((head[0], start..end as usize))
}

/// The first place at or after `from` where a record we can trust starts: a chunk, attachment,
/// metadata, channel, data-end or footer record whose every field checks out ([`check`]). Used to go on reading after a damaged stretch; a false match in random
/// bytes needs a 64-bit length that fits the file and a body that passes [`check`].
pub fn resync(buf: &[u8], from: usize) -> Option<usize> {
    (from..buf.len().saturating_sub(RECORD_HEAD_BYTES - 1)).find(|&at| {
        if !matches!(
            buf[at],
            op::CHUNK | op::ATTACHMENT | op::METADATA | op::CHANNEL | op::DATA_END | op::FOOTER
        ) {
            return false;
        }
        let Some((op, body)) = framed(buf, at) else {
            return false;
        };
        let body = &buf[body];
        match op {
            // A zstd chunk's data starts with the zstd frame magic.
            op::CHUNK => chunk_header(body)
                .is_ok_and(|c| c.compression != "zstd" || body[c.data].starts_with(&ZSTD_MAGIC)),
            _ => check(op, body).is_ok(),
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn string(s: &str) -> Vec<u8> {
        let mut v = (s.len() as u32).to_le_bytes().to_vec();
        v.extend_from_slice(s.as_bytes());
        v
    }

    #[test]
    fn a_string_longer_than_the_record_is_refused_before_any_allocation() {
        let mut body = vec![0u8; 4];
        body.extend(string("frsba/plant/raw"));
        body.extend(string("cdr"));
        body.extend(0u32.to_le_bytes());
        assert_eq!(check(op::CHANNEL, &body), Ok(()));
        // The topic's length with its top bit set: 2 GiB claimed, 26 bytes there.
        body[7] |= 0x80;
        let e = check(op::CHANNEL, &body).unwrap_err();
        assert!(e.contains("`topic`") && e.contains("offset 8"), "{e}");
    }

    #[test]
    fn an_attachment_without_its_crc_is_refused() {
        let mut body = vec![0u8; 16];
        body.extend(string("study.toml"));
        body.extend(string("application/toml"));
        body.extend(3u64.to_le_bytes());
        body.extend(b"x=1");
        assert!(check(op::ATTACHMENT, &body).unwrap_err().contains("`crc`"));
        body.extend(0u32.to_le_bytes());
        assert_eq!(check(op::ATTACHMENT, &body), Ok(()));
    }

    #[test]
    fn a_chunk_cannot_claim_more_than_its_data_can_expand_to() {
        let frame = |u, c, z: &str| ChunkFrame {
            uncompressed_bytes: u,
            compressed_bytes: c,
            compression: z.into(),
            data: 0..0,
        };
        assert!(chunk_bounds(&frame(1 << 20, 40_000, "zstd")).is_ok());
        assert!(chunk_bounds(&frame(32 * ZSTD_MAX_RATIO + 1, 32, "zstd")).is_err());
        assert!(chunk_bounds(&frame(MAX_CHUNK_UNCOMPRESSED_BYTES + 1, 1 << 20, "zstd")).is_err());
        assert!(chunk_bounds(&frame(10, 10, "")).is_ok());
        assert!(chunk_bounds(&frame(11, 10, "")).is_err());
        assert!(
            chunk_bounds(&frame(10, 10, "lz5"))
                .unwrap_err()
                .contains("lz5")
        );
    }

    #[test]
    fn a_map_must_fill_its_byte_length_exactly() {
        let mut body = string("frsba.run");
        let pair = [string("segment"), string("0")].concat();
        body.extend((pair.len() as u32 + 1).to_le_bytes());
        body.extend(&pair);
        body.push(0);
        assert!(check(op::METADATA, &body).is_err());
        let n = body.len();
        body[n - pair.len() - 5..n - pair.len() - 1]
            .copy_from_slice(&(pair.len() as u32).to_le_bytes());
        body.pop();
        assert_eq!(check(op::METADATA, &body), Ok(()));
    }
}
