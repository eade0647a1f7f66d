//! # sac-record: SAC session recordings
//!
//! A recording is an [MCAP](https://mcap.dev) file per session (the format of
//! ROS 2 bags and of Foxglove), with one JSON topic per kind of record and the
//! JSON Schema of each in the file, so any MCAP reader decodes it:
//!
//! | topic | record | one per |
//! |---|---|---|
//! | `/sac/session` | [`SessionRecord`] | file (first): model, create request, parameters |
//! | `/sac/state` | [`StateRecord`] | state accepted, with its arrival time |
//! | `/sac/action` | [`ActionRecord`] | action published: all its fields, latency |
//! | `/sac/error` | [`ErrorRecord`] | error reported, failed step |
//! | `/sac/update` | [`UpdateRecord`] | parameter update, where it took effect |
//! | `/sac/end` | [`EndRecord`] | session (last): why it ended, counters |
//!
//! [`Recorder`] writes them on its own thread from a bounded queue (a slow
//! disk drops records and counts them; it never delays a step), in parts of
//! bounded size; [`Recording`] reads them back. `sacd` records sessions with
//! it, `sac record` records from the client side, `sac replay` and `sac plot`
//! read. `docs/recording.md` is the user's guide.

#![deny(missing_docs)]

pub mod reader;
pub mod schema;
pub mod writer;

pub use reader::{ReadError, Recording};
pub use schema::{
    ActionRecord, EndRecord, ErrorRecord, FORMAT, SessionRecord, StateRecord, TOPICS, Topic, UpdateRecord, unix_ns,
};
pub use writer::{Record, RecordConfig, Recorder, SessionRecorder, file_path};
