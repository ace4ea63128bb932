//! The files of a rosbag2 bag and the messages in them, in file order:
//! MCAP (`.mcap`, the default storage since ROS 2 Jazzy; read by the `mcap`
//! crate, streaming, so memory follows the largest chunk, not the file),
//! and with the `db3` feature the older sqlite3 storage (`.db3`, by row id,
//! a page of rows at a time).

use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use super::super::FrameError;

/// A topic's type and encoding, as the bag declares them.
#[derive(Clone, Debug, PartialEq)]
pub struct TopicInfo {
    /// The topic.
    pub topic: String,
    /// The message type, e.g. `sensor_msgs/msg/Image`.
    pub type_name: String,
    /// The serialisation, `cdr` for ROS 2.
    pub encoding: String,
}

/// The files of the bag at `path`: a `.mcap` file, or a rosbag2 folder (the
/// files its `metadata.yaml` lists, or else its `.mcap` files by name).
pub fn files(path: &Path) -> Result<Vec<PathBuf>, FrameError> {
    let io = |source| FrameError::Io {
        path: path.to_owned(),
        source,
    };
    let meta = std::fs::metadata(path).map_err(io)?;
    let found = if meta.is_file() {
        vec![path.to_owned()]
    } else {
        match listed_files(path)? {
            Some(names) => names.into_iter().map(|n| path.join(n)).collect(),
            None => {
                let mut v: Vec<PathBuf> = std::fs::read_dir(path)
                    .map_err(io)?
                    .filter_map(|e| e.ok().map(|e| e.path()))
                    .filter(|p| storage_of(p).is_some())
                    .collect();
                v.sort();
                v
            }
        }
    };
    if found.is_empty() {
        return Err(FrameError::Invalid(format!(
            "{}: no .mcap or .db3 file in the bag's folder",
            path.display()
        )));
    }
    for p in &found {
        match storage_of(p) {
            Some(Storage::Mcap) => {}
            Some(Storage::Db3) if cfg!(feature = "db3") => {}
            Some(Storage::Db3) => {
                return Err(FrameError::Invalid(format!("{}: {DB3_WHY}", p.display())));
            }
            None => {
                return Err(FrameError::Invalid(format!(
                    "{}: not a bag file (.mcap or .db3)",
                    p.display()
                )));
            }
        }
    }
    Ok(found)
}

/// Why a `.db3` bag is not read by a build without the `db3` feature.
pub const DB3_WHY: &str = "a bag in sqlite3 storage (.db3), which this build does not read (the robot-side cogctl links no SQLite): use the full cogctl, or convert the bag to MCAP (`ros2 bag convert`, or rosbags-convert)";

#[derive(Clone, Copy, Debug, PartialEq)]
enum Storage {
    Mcap,
    Db3,
}

fn storage_of(path: &Path) -> Option<Storage> {
    match path.extension().and_then(|e| e.to_str()) {
        Some("mcap") => Some(Storage::Mcap),
        Some("db3") => Some(Storage::Db3),
        _ => None,
    }
}

// The file names `metadata.yaml` lists, when the folder has one.
fn listed_files(dir: &Path) -> Result<Option<Vec<String>>, FrameError> {
    let path = dir.join("metadata.yaml");
    let Ok(text) = std::fs::read_to_string(&path) else {
        return Ok(None);
    };
    let bad = |e: String| FrameError::Invalid(format!("{}: {e}", path.display()));
    let doc: yaml_serde::Value = yaml_serde::from_str(&text).map_err(|e| bad(e.to_string()))?;
    let names = doc
        .get("rosbag2_bagfile_information")
        .and_then(|i| i.get("relative_file_paths"))
        .and_then(|p| p.as_sequence())
        .ok_or_else(|| bad("no rosbag2_bagfile_information.relative_file_paths".into()))?;
    names
        .iter()
        .map(|n| {
            n.as_str()
                .map(str::to_owned)
                .ok_or_else(|| bad("a file path is not a string".into()))
        })
        .collect::<Result<_, _>>()
        .map(Some)
}

/// A message: its topic's declaration and its CDR bytes.
pub type Stored = (Arc<TopicInfo>, Vec<u8>);

/// The messages of `files`, in order.
pub fn messages(files: &[PathBuf]) -> impl Iterator<Item = Result<Stored, FrameError>> + '_ {
    files.iter().flat_map(
        |path| -> Box<dyn Iterator<Item = Result<Stored, FrameError>>> {
            match storage_of(path) {
                #[cfg(feature = "db3")]
                Some(Storage::Db3) => Box::new(db3::Messages::open(path)),
                _ => Box::new(FileMessages::open(path)),
            }
        },
    )
}

// One MCAP file's messages; an error ends it.
enum FileMessages {
    Open {
        path: PathBuf,
        reader: Box<mcap::io::MessageReader<BufReader<File>>>,
        topics: std::collections::HashMap<u16, Arc<TopicInfo>>,
        read: usize,
    },
    Failed(Option<FrameError>),
}

impl FileMessages {
    fn open(path: &Path) -> Self {
        match File::open(path) {
            Ok(f) => Self::Open {
                path: path.to_owned(),
                reader: Box::new(mcap::io::MessageReader::new(BufReader::with_capacity(
                    1 << 20,
                    f,
                ))),
                topics: Default::default(),
                read: 0,
            },
            Err(source) => Self::Failed(Some(FrameError::Io {
                path: path.to_owned(),
                source,
            })),
        }
    }
}

impl Iterator for FileMessages {
    type Item = Result<Stored, FrameError>;

    fn next(&mut self) -> Option<Self::Item> {
        let (path, reader, topics, read) = match self {
            Self::Failed(e) => return e.take().map(Err),
            Self::Open {
                path,
                reader,
                topics,
                read,
            } => (path, reader, topics, read),
        };
        match reader.next()? {
            Ok(m) => {
                *read += 1;
                let c = &m.channel;
                let info = topics
                    .entry(c.id)
                    .or_insert_with(|| {
                        Arc::new(TopicInfo {
                            topic: c.topic.clone(),
                            type_name: c.schema.as_ref().map_or(String::new(), |s| s.name.clone()),
                            encoding: c.message_encoding.clone(),
                        })
                    })
                    .clone();
                Some(Ok((info, m.data.into_owned())))
            }
            Err(e) => {
                let err = FrameError::Invalid(format!(
                    "{}: the bag is damaged after {} messages (truncated or not MCAP?): {e}",
                    path.display(),
                    read
                ));
                *self = Self::Failed(None);
                Some(Err(err))
            }
        }
    }
}

#[cfg(feature = "db3")]
mod db3 {
    //! rosbag2's sqlite3 storage: `topics` (id, name, type,
    //! serialization_format) and `messages` (id, topic_id, timestamp, data).

    use std::collections::{HashMap, VecDeque};
    use std::path::{Path, PathBuf};
    use std::sync::Arc;

    use rusqlite::{Connection, OpenFlags};

    use super::{FrameError, Stored, TopicInfo};

    // Rows read per query.
    const PAGE: i64 = 64;

    pub(super) struct Messages {
        path: PathBuf,
        conn: Option<Connection>,
        topics: HashMap<i64, Arc<TopicInfo>>,
        after: i64,
        page: VecDeque<Stored>,
        read: usize,
        failed: Option<FrameError>,
    }

    impl Messages {
        pub(super) fn open(path: &Path) -> Self {
            let mut m = Self {
                path: path.to_owned(),
                conn: None,
                topics: HashMap::new(),
                after: i64::MIN,
                page: VecDeque::new(),
                read: 0,
                failed: None,
            };
            match m.connect() {
                Ok(()) => {}
                Err(e) => m.failed = Some(m.damaged(&e)),
            }
            m
        }

        fn connect(&mut self) -> rusqlite::Result<()> {
            let conn = Connection::open_with_flags(
                &self.path,
                OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX,
            )?;
            let mut q = conn.prepare("SELECT id, name, type, serialization_format FROM topics")?;
            let rows = q.query_map([], |r| {
                Ok((
                    r.get::<_, i64>(0)?,
                    TopicInfo {
                        topic: r.get(1)?,
                        type_name: r.get(2)?,
                        encoding: r.get(3)?,
                    },
                ))
            })?;
            for row in rows {
                let (id, info) = row?;
                self.topics.insert(id, Arc::new(info));
            }
            drop(q);
            self.conn = Some(conn);
            Ok(())
        }

        fn damaged(&self, e: &dyn std::fmt::Display) -> FrameError {
            FrameError::Invalid(format!(
                "{}: the bag is damaged after {} messages (truncated or not a rosbag2 sqlite3 file?): {e}",
                self.path.display(),
                self.read
            ))
        }

        fn fill(&mut self) -> Result<(), String> {
            let Some(conn) = &self.conn else {
                return Ok(());
            };
            let s = |e: rusqlite::Error| e.to_string();
            let mut q = conn
                .prepare_cached(
                    "SELECT id, topic_id, data FROM messages WHERE id > ?1 ORDER BY id LIMIT ?2",
                )
                .map_err(s)?;
            let rows = q
                .query_map([self.after, PAGE], |r| {
                    Ok((
                        r.get::<_, i64>(0)?,
                        r.get::<_, i64>(1)?,
                        r.get::<_, Vec<u8>>(2)?,
                    ))
                })
                .map_err(s)?;
            for row in rows {
                let (id, topic, data) = row.map_err(s)?;
                self.after = id;
                let info = self.topics.get(&topic).cloned().ok_or_else(|| {
                    format!("message {id} is on topic id {topic}, which the topics table lacks")
                })?;
                self.page.push_back((info, data));
            }
            Ok(())
        }
    }

    impl Iterator for Messages {
        type Item = Result<Stored, FrameError>;

        fn next(&mut self) -> Option<Self::Item> {
            if let Some(e) = self.failed.take() {
                self.conn = None;
                return Some(Err(e));
            }
            if self.page.is_empty()
                && let Err(e) = self.fill()
            {
                self.conn = None;
                self.page.clear();
                return Some(Err(self.damaged(&e)));
            }
            let m = self.page.pop_front()?;
            self.read += 1;
            Some(Ok(m))
        }
    }
}
