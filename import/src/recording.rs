//! Recordings as a stream of messages, whatever the container: ROS1 bags (the `rosbag`
//! crate) and MCAP files (the `mcap` crate's streaming reader, so a file of any size is
//! read in constant memory). The container is recognised by its magic bytes.

use std::collections::HashMap;
use std::fs;
use std::io::Read;
use std::path::Path;

use imost_core::{Error, Result};
use mcap::records::Record;
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader};

use crate::messages::canonical_type;
use crate::wire::Encoding;

const ROSBAG_MAGIC: &[u8] = b"#ROSBAG V2.0\n";
const MCAP_MAGIC: &[u8] = b"\x89MCAP0\r\n";

/// Which container a recording is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Container {
    RosBag,
    Mcap,
}

/// One message as the recording stores it.
#[derive(Debug, Clone, Copy)]
pub struct RecordedMessage<'a> {
    pub topic: &'a str,
    /// `package/Type`, without ROS2's `/msg/`.
    pub datatype: &'a str,
    pub encoding: Encoding,
    /// When the recorder logged it, nanoseconds.
    pub log_time_ns: u64,
    pub data: &'a [u8],
}

/// Recognises the container of `path` by its first bytes.
pub fn container_of(path: &Path) -> Result<Container> {
    let mut magic = [0u8; 13];
    let mut file = fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let read = file.read(&mut magic).map_err(|e| Error::io(path, e))?;
    if magic[..read].starts_with(ROSBAG_MAGIC) {
        Ok(Container::RosBag)
    } else if magic[..read].starts_with(MCAP_MAGIC) {
        Ok(Container::Mcap)
    } else {
        Err(Error::parse(path, None, None, "neither a ROS1 bag (#ROSBAG V2.0) nor an MCAP file"))
    }
}

/// Calls `visit` on every message of the recording, in the order they are stored.
pub fn for_each_message(path: &Path, mut visit: impl FnMut(RecordedMessage<'_>) -> Result<()>) -> Result<()> {
    match container_of(path)? {
        Container::RosBag => read_rosbag(path, &mut visit),
        Container::Mcap => read_mcap(path, &mut visit),
    }
}

/// The bag header's `index_pos`: where the chunks end. `rosbag` slices the file with it
/// unchecked, so a bag whose recorder died (index_pos 0) or that was cut short would
/// panic there; it is checked here first.
fn check_rosbag_index(path: &Path) -> Result<()> {
    let bad = |message: String| Error::parse(path, None, None, message);
    let length = fs::metadata(path).map_err(|e| Error::io(path, e))?.len();
    let mut head = Vec::new();
    fs::File::open(path)
        .map_err(|e| Error::io(path, e))?
        .take(64 * 1024)
        .read_to_end(&mut head)
        .map_err(|e| Error::io(path, e))?;
    let u32_at = |at: usize| head.get(at..at + 4).map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize);
    let header_len = u32_at(ROSBAG_MAGIC.len()).ok_or_else(|| bad("the bag ends inside its header".into()))?;
    let (mut at, end) = (ROSBAG_MAGIC.len() + 4, ROSBAG_MAGIC.len() + 4 + header_len);
    let header_end = end.checked_add(4).ok_or_else(|| bad("bad bag header length".into()))?;
    let data_len = u32_at(end).ok_or_else(|| bad("the bag ends inside its header".into()))?;
    let start = header_end + data_len;
    let mut index_pos = None;
    while at + 4 <= end {
        let field_len = u32_at(at).unwrap_or(usize::MAX);
        let field =
            head.get(at + 4..(at + 4).saturating_add(field_len)).ok_or_else(|| bad("bad bag header field".into()))?;
        if let Some(value) = field.strip_prefix(b"index_pos=") {
            index_pos = value.try_into().ok().map(u64::from_le_bytes);
        }
        at += 4 + field_len;
    }
    let index_pos = index_pos.ok_or_else(|| bad("the bag header has no index_pos".into()))?;
    if index_pos < start as u64 || index_pos > length {
        return Err(bad(format!(
            "the bag was not closed or is truncated (its index starts at byte {index_pos}, the file has {length}); \
             `rosbag reindex` repairs a bag whose recorder died"
        )));
    }
    Ok(())
}

fn read_rosbag(path: &Path, visit: &mut dyn FnMut(RecordedMessage<'_>) -> Result<()>) -> Result<()> {
    use rosbag::{ChunkRecord, MessageRecord, RosBag};
    let corrupt = |e: rosbag::Error| Error::parse(path, None, None, format!("corrupt ROS bag: {e}"));
    check_rosbag_index(path)?;
    let bag = RosBag::new(path).map_err(|e| Error::parse(path, None, None, e.to_string()))?;
    let mut connections: HashMap<u32, (String, String)> = HashMap::new();
    for record in bag.chunk_records() {
        let ChunkRecord::Chunk(chunk) = record.map_err(corrupt)? else {
            continue;
        };
        for message in chunk.messages() {
            match message.map_err(corrupt)? {
                MessageRecord::Connection(connection) => {
                    connections.insert(connection.id, (connection.topic.to_owned(), canonical_type(connection.tp)));
                }
                MessageRecord::MessageData(data) => {
                    let (topic, datatype) = connections.get(&data.conn_id).ok_or_else(|| {
                        Error::parse(
                            path,
                            None,
                            None,
                            format!("message on connection {} before its record", data.conn_id),
                        )
                    })?;
                    visit(RecordedMessage {
                        topic,
                        datatype,
                        encoding: Encoding::Ros1,
                        log_time_ns: data.time,
                        data: data.data,
                    })?;
                }
            }
        }
    }
    Ok(())
}

fn read_mcap(path: &Path, visit: &mut dyn FnMut(RecordedMessage<'_>) -> Result<()>) -> Result<()> {
    let corrupt = |e: mcap::McapError| Error::parse(path, None, None, format!("corrupt MCAP file: {e}"));
    let mut file = fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut reader = LinearReader::new();
    let mut schemas: HashMap<u16, String> = HashMap::new();
    // Channel id → (topic, type, encoding).
    let mut channels: HashMap<u16, (String, String, Option<Encoding>)> = HashMap::new();
    while let Some(event) = reader.next_event() {
        match event.map_err(corrupt)? {
            LinearReadEvent::ReadRequest(need) => {
                let read = file.read(reader.insert(need)).map_err(|e| Error::io(path, e))?;
                reader.notify_read(read);
            }
            LinearReadEvent::Record { opcode, data } => match mcap::parse_record(opcode, data).map_err(corrupt)? {
                Record::Schema { header, .. } => {
                    schemas.insert(header.id, canonical_type(&header.name));
                }
                Record::Channel(channel) => {
                    let datatype = schemas.get(&channel.schema_id).cloned().unwrap_or_default();
                    let encoding = match channel.message_encoding.as_str() {
                        "ros1" => Some(Encoding::Ros1),
                        "cdr" => Some(Encoding::Cdr),
                        _ => None,
                    };
                    channels.insert(channel.id, (channel.topic, datatype, encoding));
                }
                Record::Message { header, data } => {
                    let (topic, datatype, encoding) = channels.get(&header.channel_id).ok_or_else(|| {
                        Error::parse(
                            path,
                            None,
                            None,
                            format!("message on channel {} before its record", header.channel_id),
                        )
                    })?;
                    // Messages in other encodings (JSON, protobuf) are none of ROS's types.
                    if let Some(encoding) = *encoding {
                        visit(RecordedMessage {
                            topic,
                            datatype,
                            encoding,
                            log_time_ns: header.log_time,
                            data: &data,
                        })?;
                    }
                }
                _ => {}
            },
        }
    }
    Ok(())
}

/// Topics of a recording with their type and message count, for `imost import --list`
/// and for error messages that say what the recording does hold.
pub fn topics(path: &Path) -> Result<Vec<(String, String, usize)>> {
    let mut seen: Vec<(String, String, usize)> = Vec::new();
    for_each_message(path, |m| {
        match seen.iter_mut().find(|(topic, ..)| topic == m.topic) {
            Some(entry) => entry.2 += 1,
            None => seen.push((m.topic.to_owned(), m.datatype.to_owned(), 1)),
        }
        Ok(())
    })?;
    seen.sort();
    Ok(seen)
}
