//! The recorder: one writer thread for every recorded session, fed through a bounded queue.
//!
//! A decision never waits for it: a record that finds the queue full is dropped, counted
//! (`rowguard_recording_dropped_total`) and noted in the session's file, which is then
//! marked incomplete. Encoding and compression run on the writer thread. Every
//! `flush_interval_s` the writer ends each file's current chunk and hands it to the
//! operating system, so a crash loses at most that interval; it also starts a new part of
//! any file past `max_file_mib` and removes the directory's oldest finished files past
//! `max_dir_mib`.

use super::schema::{Schema, schemas};
use super::{
    ChunkCompression, DECISION_TOPIC, EVENT_TOPIC, Event, FRAME_TOPIC, RecordingConfig,
    SCENE_TOPIC, SESSION_TOPIC, STEP_TOPIC, SessionHeader, StepRecord,
};
use crate::sensors::Frame;
use crate::service::api::DecisionOut;
use crate::service::grpc::{decision_to, frame_to, step_to};
use crate::service::scene::{SceneBuilder, SceneFrame};
use mcap::write::NoSeek;
use prometheus_client::metrics::counter::Counter;
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU8, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TryRecvError, TrySendError};
use std::time::{Duration, Instant, SystemTime};

/// The most a chunk holds before it is ended, uncompressed bytes (one LZ4 block).
const CHUNK_BYTES: u64 = 64 << 10;
/// The buffer between a file's writer and the system: a short session's file whole.
const OUTPUT_BUFFER: usize = 32 << 10;

/// Where a file's records go: its buffer, with the position counted instead of asked
/// of the system.
type Output = NoSeek<BufWriter<File>>;

/// How often the writer takes what the queue holds.
const BATCH: Duration = Duration::from_millis(20);

/// What the sessions hand the writer.
enum Command {
    Open(Box<SessionHeader>, Arc<Shared>),
    Frame {
        index: u64,
        frame: Box<Frame>,
        step: Box<StepRecord>,
    },
    Decision(Box<DecisionOut>),
    Event(Event),
    Close,
    /// Finish every file and stop; answered when done.
    Finish(SyncSender<()>),
}

/// What a session and the writer share about its recording.
struct Shared {
    /// Records the queue had no room for.
    dropped: AtomicU64,
    /// Where the session stands, a [`SessionEnd`] as its `u8`.
    end: AtomicU8,
}

/// Whether a session has ended, and who ends its file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
enum SessionEnd {
    /// The session goes on.
    Open = 0,
    /// It has ended, and its `Close` is in the queue behind every record it sent: the
    /// writer ends the file when it reaches the `Close`, not at a flush that would come
    /// before the records still queued (which would be lost uncounted).
    CloseQueued = 1,
    /// It has ended, and the full queue refused its `Close`. Its records may still be
    /// queued, so the next flush only marks the refusal seen.
    CloseRefused = 2,
    /// A flush saw the refusal; the writer has drained its queue since, taking every
    /// record the session queued before it, so the next flush ends the file.
    RefusalSeen = 3,
}

impl SessionEnd {
    /// The state stored as `v` by [`Shared::set_end`], which stores no other values.
    fn from_u8(v: u8) -> Self {
        match v {
            1 => SessionEnd::CloseQueued,
            2 => SessionEnd::CloseRefused,
            3 => SessionEnd::RefusalSeen,
            _ => SessionEnd::Open,
        }
    }
}

impl Default for Shared {
    fn default() -> Self {
        Shared {
            dropped: AtomicU64::new(0),
            end: AtomicU8::new(SessionEnd::Open as u8),
        }
    }
}

impl Shared {
    fn set_end(&self, end: SessionEnd) {
        self.end.store(end as u8, Ordering::Release);
    }

    /// At a flush: whether the writer must end the file now. A refused `Close` is first
    /// marked seen, and the file ended at the flush after, once a drain of the queue has
    /// taken the records the session sent before its end.
    fn end_at_flush(&self) -> bool {
        match SessionEnd::from_u8(self.end.load(Ordering::Acquire)) {
            SessionEnd::RefusalSeen => true,
            SessionEnd::CloseRefused => {
                self.set_end(SessionEnd::RefusalSeen);
                false
            }
            SessionEnd::Open | SessionEnd::CloseQueued => false,
        }
    }
}

/// The counters the recorder reports in the service's metrics.
#[derive(Clone, Default)]
pub struct RecorderMetrics {
    /// Records dropped because the queue was full.
    pub dropped: Counter,
    /// Files that could not be created or written.
    pub errors: Counter,
    /// Finished files removed under the directory's cap.
    pub removed: Counter,
}

/// The service's recorder: opens a [`SessionRecording`] per recorded session.
pub struct Recorder {
    tx: SyncSender<(u64, Command)>,
    next: AtomicU64,
    metrics: RecorderMetrics,
}

impl Recorder {
    /// A recorder writing to `config.dir` (created if missing), with its writer thread.
    pub fn start(config: &RecordingConfig, metrics: RecorderMetrics) -> std::io::Result<Self> {
        let dir = config
            .dir
            .clone()
            .ok_or_else(|| std::io::Error::other("no recording directory"))?;
        std::fs::create_dir_all(&dir)?;
        let (tx, rx) = std::sync::mpsc::sync_channel(config.queue);
        let writer = Writer::new(dir, config, metrics.clone());
        std::thread::Builder::new()
            .name("rowguard-recorder".into())
            .spawn(move || writer.run(rx))?;
        Ok(Recorder {
            tx,
            next: AtomicU64::new(0),
            metrics,
        })
    }

    /// Finishes every open file (summary and all) and stops the writer, waiting at most
    /// `timeout`: the server's last act, so that a clean stop leaves whole files. Records
    /// sent later are dropped and counted.
    pub fn finish(&self, timeout: Duration) {
        let (done, wait) = std::sync::mpsc::sync_channel(1);
        let deadline = Instant::now() + timeout;
        let mut command = (u64::MAX, Command::Finish(done));
        // The queue may be full: retry until there is room or the time is up.
        loop {
            match self.tx.try_send(command) {
                Ok(()) => break,
                Err(TrySendError::Full(c)) if Instant::now() < deadline => {
                    command = c;
                    std::thread::sleep(Duration::from_millis(5));
                }
                Err(_) => return,
            }
        }
        let _ = wait.recv_timeout(deadline.saturating_duration_since(Instant::now()));
    }

    /// Begins the recording of a session described by `header`.
    pub fn open(&self, header: SessionHeader) -> SessionRecording {
        let recording = SessionRecording {
            key: self.next.fetch_add(1, Ordering::Relaxed),
            tx: self.tx.clone(),
            shared: Arc::new(Shared::default()),
            dropped_metric: self.metrics.dropped.clone(),
        };
        recording.send(Command::Open(Box::new(header), recording.shared.clone()));
        recording
    }
}

/// One session's recording: what the session records goes through here. Dropping it ends
/// the recording (the writer finishes the file).
pub struct SessionRecording {
    key: u64,
    tx: SyncSender<(u64, Command)>,
    shared: Arc<Shared>,
    dropped_metric: Counter,
}

impl SessionRecording {
    fn send(&self, command: Command) {
        match self.tx.try_send((self.key, command)) {
            Ok(()) => {}
            Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
                self.shared.dropped.fetch_add(1, Ordering::Relaxed);
                self.dropped_metric.inc();
            }
        }
    }

    /// Records frame `index` as it was decided, and what the session kept of it.
    pub fn frame(&self, index: u64, frame: Frame, step: StepRecord) {
        self.send(Command::Frame {
            index,
            frame: Box::new(frame),
            step: Box::new(step),
        });
    }

    /// Records an answer sent.
    pub fn decision(&self, decision: &DecisionOut) {
        self.send(Command::Decision(Box::new(decision.clone())));
    }

    /// Records an event.
    pub fn event(&self, event: Event) {
        self.send(Command::Event(event));
    }

    /// Records the writer has not had so far.
    pub fn dropped(&self) -> u64 {
        self.shared.dropped.load(Ordering::Relaxed)
    }
}

impl Drop for SessionRecording {
    fn drop(&mut self) {
        // Marked queued first, so that a flush before the send never ends the file ahead
        // of its queued records; if the queue is full the next flush ends it.
        self.shared.set_end(SessionEnd::CloseQueued);
        if self.tx.try_send((self.key, Command::Close)).is_err() {
            self.shared.set_end(SessionEnd::CloseRefused);
        }
    }
}

fn unix_ns() -> u64 {
    SystemTime::now()
        .duration_since(SystemTime::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// The channel ids of one file.
struct Channels {
    frame: u16,
    decision: u16,
    step: u16,
    event: u16,
    scene: u16,
}

/// What the file's scene channel needs: the session's builder, the last frames recorded
/// and the answers still waiting for theirs (an answer may reach the writer before its
/// frame, which the planning thread records after answering), and whether this part has
/// had the junction yet.
#[derive(Default)]
struct SceneState {
    builder: Option<SceneBuilder>,
    frames: std::collections::VecDeque<(u64, SceneFrame)>,
    waiting: Vec<DecisionOut>,
    junction_sent: bool,
}

/// Frames, and answers waiting for their frame, that the scene keeps.
const SCENE_KEPT: usize = 8;

/// One session's file being written.
struct OpenFile {
    header: SessionHeader,
    /// The path of part 0 without `.mcap`; part k is `<base>.<k>.mcap`.
    base: PathBuf,
    path: PathBuf,
    mcap: mcap::Writer<Output>,
    /// A second handle on the file, for its length.
    file: File,
    channels: Channels,
    shared: Option<Arc<Shared>>,
    /// Drops already noted in the file.
    noted: u64,
    sequence: u32,
    scene: SceneState,
    /// The buffer each message is encoded into before it is written (kept between
    /// messages: no allocation per message).
    scratch: Vec<u8>,
}

/// A scratch buffer grown past this by a large message (a lidar batch) is let go.
const SCRATCH_KEPT: usize = 64 * 1024;

/// The path of part `part` of the recording whose part 0 is `<base>.mcap`.
pub(super) fn part_path(base: &Path, part: u32) -> PathBuf {
    let name = base
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    match part {
        0 => base.with_file_name(format!("{name}.mcap")),
        k => base.with_file_name(format!("{name}.{k}.mcap")),
    }
}

/// How the recorder writes every file: chunked, compressed as `compression` says, by the
/// writer thread alone.
fn write_options(compression: ChunkCompression) -> mcap::WriteOptions {
    mcap::WriteOptions::new()
        .profile("rowguard")
        .library(concat!("rowguard ", env!("CARGO_PKG_VERSION")))
        .compression(match compression {
            ChunkCompression::Lz4 => Some(mcap::Compression::Lz4),
            ChunkCompression::Zstd => Some(mcap::Compression::Zstd),
            ChunkCompression::None => None,
        })
        // zstd would otherwise compress on a thread per physical core, beside the
        // planning pool.
        .compression_threads(0)
        // A chunk is made in memory and written whole: a chunk written in place is
        // patched by seeking back, and each seek of a buffered file empties its buffer
        // (25 `lseek`s and 22 `write`s for a short session's file, measured). It ends at
        // the flush interval or at `CHUNK_BYTES`, which bounds the memory it holds.
        .disable_seeking(true)
        .chunk_size(Some(CHUNK_BYTES))
        // An LZ4 chunk carries the LZ4 frame's own content checksum, which its reader
        // checks; the chunk CRC would check the same bytes twice.
        .calculate_chunk_crcs(compression != ChunkCompression::Lz4)
}

fn mcap_error(e: mcap::McapError) -> std::io::Error {
    std::io::Error::other(e.to_string())
}

impl OpenFile {
    fn create(
        base: PathBuf,
        header: SessionHeader,
        options: &mcap::WriteOptions,
    ) -> std::io::Result<Self> {
        let path = part_path(&base, header.part);
        let file = File::options().write(true).create_new(true).open(&path)?;
        let second = file.try_clone()?;
        let output = NoSeek::new(BufWriter::with_capacity(OUTPUT_BUFFER, file));
        let mut mcap = options.clone().create(output).map_err(mcap_error)?;
        let none = BTreeMap::new();
        let json = |mcap: &mut mcap::Writer<_>, topic| mcap.add_channel(0, topic, "json", &none);
        let proto = |mcap: &mut mcap::Writer<_>, schema: &Schema, topic| {
            let id = mcap.add_schema(schema.name, "protobuf", &schema.data)?;
            mcap.add_channel(id, topic, "protobuf", &none)
        };
        let schemas = schemas();
        let session = json(&mut mcap, SESSION_TOPIC).map_err(mcap_error)?;
        let channels = Channels {
            frame: proto(&mut mcap, &schemas.frame, FRAME_TOPIC).map_err(mcap_error)?,
            decision: proto(&mut mcap, &schemas.decision, DECISION_TOPIC).map_err(mcap_error)?,
            step: proto(&mut mcap, &schemas.step, STEP_TOPIC).map_err(mcap_error)?,
            event: json(&mut mcap, EVENT_TOPIC).map_err(mcap_error)?,
            scene: {
                use foxglove::Encode;
                let schema = foxglove::messages::SceneUpdate::get_schema()
                    .ok_or_else(|| std::io::Error::other("no SceneUpdate schema"))?;
                let id = mcap
                    .add_schema(&schema.name, &schema.encoding, &schema.data)
                    .map_err(mcap_error)?;
                mcap.add_channel(id, SCENE_TOPIC, "protobuf", &none)
                    .map_err(mcap_error)?
            },
        };
        // A context the session was opened with is valid; the scene is skipped otherwise.
        let builder = crate::service::core::junction_of(&header.context)
            .ok()
            .map(|layout| SceneBuilder::new(&layout, header.context.ego_vehicle));
        let mut open = OpenFile {
            header,
            base,
            path,
            mcap,
            file: second,
            channels,
            shared: None,
            noted: 0,
            sequence: 0,
            scene: SceneState {
                builder,
                ..SceneState::default()
            },
            scratch: Vec::new(),
        };
        let data = serde_json::to_vec(&open.header).map_err(std::io::Error::other)?;
        open.write(session, None, 0, &data)?;
        Ok(open)
    }

    /// Writes one message; `sequence` is a frame's index on the frame and decision
    /// topics, else the file's own count.
    fn write(
        &mut self,
        channel: u16,
        sequence: Option<u64>,
        publish_ns: u64,
        data: &[u8],
    ) -> std::io::Result<()> {
        let sequence = match sequence {
            Some(index) => u32::try_from(index).unwrap_or(u32::MAX),
            None => {
                self.sequence = self.sequence.wrapping_add(1);
                self.sequence
            }
        };
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence,
            log_time: unix_ns(),
            publish_time: publish_ns,
        };
        self.mcap
            .write_to_known_channel(&header, data)
            .map_err(mcap_error)
    }

    /// Writes the message `encode` puts into the scratch buffer.
    fn write_encoded(
        &mut self,
        channel: u16,
        sequence: Option<u64>,
        publish_ns: u64,
        encode: impl FnOnce(&mut Vec<u8>) -> std::io::Result<()>,
    ) -> std::io::Result<()> {
        let mut buf = std::mem::take(&mut self.scratch);
        buf.clear();
        let written =
            encode(&mut buf).and_then(|()| self.write(channel, sequence, publish_ns, &buf));
        if buf.capacity() <= SCRATCH_KEPT {
            self.scratch = buf;
        }
        written
    }

    fn protobuf(
        &mut self,
        channel: u16,
        sequence: Option<u64>,
        publish_ns: u64,
        message: &impl prost::Message,
    ) -> std::io::Result<()> {
        self.write_encoded(channel, sequence, publish_ns, |buf| {
            message.encode(buf).map_err(std::io::Error::other)
        })
    }

    fn json(
        &mut self,
        channel: u16,
        publish_ns: u64,
        value: &impl serde::Serialize,
    ) -> std::io::Result<()> {
        self.write_encoded(channel, None, publish_ns, |buf| {
            serde_json::to_writer(buf, value).map_err(std::io::Error::other)
        })
    }

    fn record(&mut self, command: Command) -> std::io::Result<()> {
        let ns = |s: f64| {
            if s.is_finite() && s > 0.0 {
                (s * 1e9) as u64
            } else {
                0
            }
        };
        match command {
            Command::Frame {
                index,
                mut frame,
                step,
            } => {
                let shown = SceneFrame::of(&frame);
                // The lidar bytes move into the message instead of being copied.
                let points: Vec<Vec<u8>> = frame
                    .lidar
                    .iter_mut()
                    .map(|b| std::mem::take(&mut b.data))
                    .collect();
                let mut message = frame_to(&frame);
                for (batch, data) in message.lidar.iter_mut().zip(points) {
                    batch.data = data;
                }
                self.protobuf(
                    self.channels.frame,
                    Some(index),
                    ns(frame.timestamp_s),
                    &message,
                )?;
                self.protobuf(
                    self.channels.step,
                    None,
                    ns(step.timestamp_s),
                    &step_to(&step),
                )?;
                self.scene_frame(index, shown)
            }
            Command::Decision(d) => {
                let message = decision_to(&d);
                self.protobuf(self.channels.decision, Some(d.frame_index), 0, &message)?;
                if self.scene.frames.iter().any(|(k, _)| *k == d.frame_index) {
                    self.scene_of(&d)
                } else {
                    if self.scene.waiting.len() >= SCENE_KEPT {
                        self.scene.waiting.remove(0);
                    }
                    self.scene.waiting.push(*d);
                    Ok(())
                }
            }
            Command::Event(e) => self.json(self.channels.event, 0, &e),
            Command::Open(..) | Command::Close | Command::Finish(_) => Ok(()),
        }
    }

    /// Keeps frame `index` for the scene, and writes the scenes of the answers that
    /// waited for it.
    fn scene_frame(&mut self, index: u64, frame: SceneFrame) -> std::io::Result<()> {
        if self.scene.builder.is_none() {
            return Ok(());
        }
        if self.scene.frames.len() >= SCENE_KEPT {
            self.scene.frames.pop_front();
        }
        self.scene.frames.push_back((index, frame));
        let (ready, waiting): (Vec<_>, Vec<_>) = std::mem::take(&mut self.scene.waiting)
            .into_iter()
            .partition(|d| d.frame_index == index);
        self.scene.waiting = waiting;
        for d in ready {
            self.scene_of(&d)?;
        }
        Ok(())
    }

    /// Writes the scene of decision `d` on its frame.
    fn scene_of(&mut self, d: &DecisionOut) -> std::io::Result<()> {
        use foxglove::Encode;
        let Some(builder) = &self.scene.builder else {
            return Ok(());
        };
        let Some((_, frame)) = self.scene.frames.iter().find(|(k, _)| *k == d.frame_index) else {
            return Ok(());
        };
        let update = builder.update(frame, d, !self.scene.junction_sent);
        let publish = (frame.timestamp_s.max(0.0) * 1e9) as u64;
        self.scene.junction_sent = true;
        self.write_encoded(self.channels.scene, Some(d.frame_index), publish, |buf| {
            update.encode(buf).map_err(std::io::Error::other)
        })
    }

    /// Notes in the file any records dropped since the last note.
    fn note_drops(&mut self) -> std::io::Result<()> {
        let dropped = self
            .shared
            .as_ref()
            .map_or(0, |s| s.dropped.load(Ordering::Relaxed));
        if dropped > self.noted {
            self.noted = dropped;
            self.json(self.channels.event, 0, &Event::Dropped { count: dropped })?;
        }
        Ok(())
    }

    /// Ends the file: the summary, and metadata saying whether the recording is whole;
    /// returns its length.
    fn finish(mut self) -> std::io::Result<u64> {
        self.note_drops()?;
        let metadata = mcap::records::Metadata {
            name: "rowguard.recording".into(),
            metadata: BTreeMap::from([
                ("complete".to_string(), (self.noted == 0).to_string()),
                ("dropped".to_string(), self.noted.to_string()),
            ]),
        };
        self.mcap.write_metadata(&metadata).map_err(mcap_error)?;
        self.mcap.finish().map_err(mcap_error)?;
        std::io::Write::flush(&mut self.mcap.into_inner())?;
        Ok(self.file.metadata()?.len())
    }
}

/// The writer thread's state.
struct Writer {
    dir: PathBuf,
    max_file_bytes: u64,
    max_dir_bytes: u64,
    interval: Duration,
    /// How every file is written (made once: making it reads `/proc/cpuinfo`).
    options: mcap::WriteOptions,
    files: HashMap<u64, OpenFile>,
    /// The bytes of the directory's finished files as far as the writer knows (counted
    /// when it finishes one; `None` until the directory is first listed), so that it is
    /// listed only when that may pass the cap.
    finished_bytes: Option<u64>,
    metrics: RecorderMetrics,
}

impl Writer {
    /// A writer to `dir` under `config`'s limits, with no file open yet.
    fn new(dir: PathBuf, config: &RecordingConfig, metrics: RecorderMetrics) -> Self {
        Writer {
            dir,
            max_file_bytes: config.max_file_mib.saturating_mul(1 << 20),
            max_dir_bytes: config.max_dir_mib.saturating_mul(1 << 20),
            interval: Duration::from_secs_f64(config.flush_interval_s),
            options: write_options(config.compression),
            files: HashMap::new(),
            finished_bytes: None,
            metrics,
        }
    }

    /// Takes what the queue holds every [`BATCH`], never waiting on it: a session's send
    /// then wakes no thread (a wake per record cost more than the writing, measured).
    fn run(mut self, rx: Receiver<(u64, Command)>) {
        let mut next_flush = Instant::now() + self.interval;
        loop {
            loop {
                match rx.try_recv() {
                    Ok((_, Command::Finish(done))) => {
                        self.finish_all();
                        let _ = done.send(());
                        return;
                    }
                    Ok((key, command)) => self.handle(key, command),
                    Err(TryRecvError::Empty) => break,
                    Err(TryRecvError::Disconnected) => {
                        self.finish_all();
                        return;
                    }
                }
            }
            if Instant::now() >= next_flush {
                self.flush_all();
                next_flush = Instant::now() + self.interval;
            }
            std::thread::sleep(BATCH.min(self.interval));
        }
    }

    fn finish_all(&mut self) {
        let keys: Vec<u64> = self.files.keys().copied().collect();
        for key in keys {
            self.handle(key, Command::Close);
        }
    }

    fn failed(&self, what: &str, path: &Path, e: &std::io::Error) {
        self.metrics.errors.inc();
        tracing::warn!(path = %path.display(), error = %e, "recording: {what}");
    }

    fn handle(&mut self, key: u64, command: Command) {
        match command {
            Command::Open(header, shared) => {
                let stamp = header.opened_unix_ms;
                let base = self.dir.join(format!("{}-{stamp}", header.session_id));
                match OpenFile::create(base.clone(), *header, &self.options) {
                    Ok(mut file) => {
                        file.shared = Some(shared);
                        self.files.insert(key, file);
                    }
                    Err(e) => self.failed("creating the file", &part_path(&base, 0), &e),
                }
            }
            Command::Close => {
                if let Some(file) = self.files.remove(&key) {
                    let path = file.path.clone();
                    match file.finish() {
                        Ok(len) => self.finished(len),
                        Err(e) => self.failed("finishing the file", &path, &e),
                    }
                }
            }
            command => {
                let Some(file) = self.files.get_mut(&key) else {
                    return;
                };
                if let Err(e) = file.record(command) {
                    let path = file.path.clone();
                    self.failed("writing", &path, &e);
                }
            }
        }
    }

    /// Hands every file's data to the system, then rotates, closes and caps.
    fn flush_all(&mut self) {
        let mut ended = Vec::new();
        let mut full = Vec::new();
        for (&key, file) in self.files.iter_mut() {
            let flushed = file
                .note_drops()
                .and_then(|()| file.mcap.flush().map_err(mcap_error));
            if let Err(e) = flushed {
                self.metrics.errors.inc();
                tracing::warn!(path = %file.path.display(), error = %e, "recording: flushing");
            }
            if file.shared.as_ref().is_some_and(|s| s.end_at_flush()) {
                ended.push(key);
            } else if file
                .file
                .metadata()
                .is_ok_and(|m| m.len() > self.max_file_bytes)
            {
                full.push(key);
            }
        }
        for key in ended {
            self.handle(key, Command::Close);
        }
        for key in full {
            self.rotate(key);
        }
        self.cap();
    }

    /// Ends the file of `key` and begins its next part.
    fn rotate(&mut self, key: u64) {
        let Some(file) = self.files.remove(&key) else {
            return;
        };
        let (base, shared, noted) = (file.base.clone(), file.shared.clone(), file.noted);
        let (frames, waiting) = (file.scene.frames.clone(), file.scene.waiting.clone());
        let mut header = file.header.clone();
        header.part += 1;
        let path = file.path.clone();
        match file.finish() {
            Ok(len) => self.finished(len),
            Err(e) => self.failed("finishing a part", &path, &e),
        }
        match OpenFile::create(base.clone(), header.clone(), &self.options) {
            Ok(mut next) => {
                next.shared = shared;
                next.noted = noted;
                (next.scene.frames, next.scene.waiting) = (frames, waiting);
                self.files.insert(key, next);
            }
            Err(e) => self.failed("creating the next part", &part_path(&base, header.part), &e),
        }
    }

    /// Counts a file of `len` bytes finished.
    fn finished(&mut self, len: u64) {
        if let Some(bytes) = &mut self.finished_bytes {
            *bytes += len;
        }
    }

    /// Removes the oldest finished recordings while the directory is over its cap.
    fn cap(&mut self) {
        if self.max_dir_bytes == 0 || self.finished_bytes.is_some_and(|b| b <= self.max_dir_bytes) {
            return;
        }
        let open: Vec<&Path> = self.files.values().map(|f| f.path.as_path()).collect();
        let Ok(entries) = std::fs::read_dir(&self.dir) else {
            return;
        };
        let mut files: Vec<(SystemTime, u64, PathBuf)> = entries
            .filter_map(Result::ok)
            .filter(|e| e.path().extension().is_some_and(|x| x == "mcap"))
            .filter_map(|e| {
                let m = e.metadata().ok()?;
                Some((m.modified().ok()?, m.len(), e.path()))
            })
            .collect();
        let mut total: u64 = files.iter().map(|f| f.1).sum();
        files.sort();
        // Open files count too (at their length now): the next listing comes a little early.
        self.finished_bytes = Some(total);
        for (_, len, path) in files {
            if total <= self.max_dir_bytes {
                break;
            }
            if open.contains(&path.as_path()) {
                continue;
            }
            match std::fs::remove_file(&path) {
                Ok(()) => {
                    total -= len;
                    self.finished_bytes = Some(total);
                    self.metrics.removed.inc();
                    tracing::info!(path = %path.display(), "recording removed: the directory is over its cap");
                }
                Err(e) => {
                    self.metrics.errors.inc();
                    tracing::warn!(path = %path.display(), error = %e, "recording: removing");
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::{FORMAT, Recording};
    use super::*;
    use crate::intersection::{Approach, Control, Route};
    use crate::pipeline::{PlannerKind, SessionDefaults};
    use crate::sensors::LidarBatch;
    use crate::service::api::{IntersectionContext, SessionSettings};

    /// Each session end reads back as itself from the `u8` the writer stores.
    #[test]
    fn a_session_end_reads_back_from_its_byte() {
        for end in [
            SessionEnd::Open,
            SessionEnd::CloseQueued,
            SessionEnd::CloseRefused,
            SessionEnd::RefusalSeen,
        ] {
            let shared = Shared::default();
            shared.set_end(end);
            assert_eq!(SessionEnd::from_u8(shared.end.load(Ordering::Acquire)), end);
        }
    }

    fn scratch(name: &str) -> PathBuf {
        let dir =
            std::env::temp_dir().join(format!("rowguard-writer-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    fn header(id: &str, opened_unix_ms: u64) -> SessionHeader {
        SessionHeader {
            format: FORMAT.into(),
            part: 0,
            session_id: id.into(),
            client: "test".into(),
            planner: PlannerKind::Fsm,
            settings: SessionSettings::default(),
            context: IntersectionContext {
                control: Control::AllWayStop,
                ego_approach: Approach::South,
                ego_route: Route::Straight,
                ego_vehicle: Default::default(),
                junction: Default::default(),
            },
            defaults: SessionDefaults::default(),
            rowguard_version: "test".into(),
            opened_unix_ms,
        }
    }

    /// A frame carrying `bytes` of incompressible lidar data.
    fn heavy_frame(t: f64, bytes: usize) -> Frame {
        let mut x: u64 = 0x9E37_79B9_7F4A_7C15 ^ t.to_bits();
        let data = (0..bytes)
            .map(|_| {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                x as u8
            })
            .collect();
        Frame {
            timestamp_s: t,
            lidar: vec![LidarBatch {
                sensor_id: "top".into(),
                fields: Vec::new(),
                point_step: 12,
                point_count: (bytes / 12) as u32,
                data,
            }],
            ..Frame::default()
        }
    }

    fn step(frame_index: u64) -> StepRecord {
        StepRecord {
            frame_index,
            timestamp_s: frame_index as f64,
            committed_fallback: false,
            fallback: crate::pomdp::right_of_way::RowAction::Stop,
            search_cut: false,
            belief: None,
        }
    }

    /// A version 1 recording, whose step records are JSON, still reads: its steps
    /// come back as they were written.
    #[test]
    fn a_first_version_recording_with_json_steps_still_reads() {
        let dir = scratch("v1");
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("v1-1.mcap");
        let mut mcap = mcap::Writer::new(BufWriter::new(File::create(&path).unwrap())).unwrap();
        let none = BTreeMap::new();
        let session = mcap.add_channel(0, SESSION_TOPIC, "json", &none).unwrap();
        let steps = mcap.add_channel(0, STEP_TOPIC, "json", &none).unwrap();
        let old = SessionHeader {
            format: "rowguard-recording/1".into(),
            ..header("v1", 1)
        };
        let mut written = vec![step(0), step(1)];
        written[1].search_cut = true;
        let mut put = |channel, sequence, data: Vec<u8>| {
            let header = mcap::records::MessageHeader {
                channel_id: channel,
                sequence,
                log_time: 0,
                publish_time: 0,
            };
            mcap.write_to_known_channel(&header, &data).unwrap();
        };
        put(session, 0, serde_json::to_vec(&old).unwrap());
        for s in &written {
            put(steps, s.frame_index as u32, serde_json::to_vec(s).unwrap());
        }
        mcap.finish().unwrap();
        drop(mcap);
        let read = Recording::read(&path).unwrap();
        assert_eq!(read.header().format, "rowguard-recording/1");
        assert_eq!(read.steps.into_values().collect::<Vec<_>>(), written);
        let _ = std::fs::remove_dir_all(&dir);
    }

    fn config(dir: &Path) -> RecordingConfig {
        RecordingConfig {
            dir: Some(dir.to_path_buf()),
            flush_interval_s: 0.02,
            ..RecordingConfig::default()
        }
    }

    fn mcap_files(dir: &Path) -> Vec<PathBuf> {
        let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
            .unwrap()
            .filter_map(Result::ok)
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
            .collect();
        files.sort();
        files
    }

    #[test]
    fn a_file_past_its_size_continues_in_a_next_part_that_reads_as_one_recording() {
        let dir = scratch("rotate");
        let recorder = Recorder::start(
            &RecordingConfig {
                max_file_mib: 1,
                ..config(&dir)
            },
            RecorderMetrics::default(),
        )
        .unwrap();
        let session = recorder.open(header("rotate", 1));
        for k in 0..4 {
            session.frame(k, heavy_frame(k as f64, 700_000), step(k));
            // Each flush sees the file's size; one frame per flush.
            std::thread::sleep(Duration::from_millis(60));
        }
        drop(session);
        recorder.finish(Duration::from_secs(5));
        let files = mcap_files(&dir);
        assert!(files.len() >= 2, "{files:?}");
        let recording = Recording::read(&dir.join("rotate-1.mcap")).unwrap();
        assert_eq!(recording.parts.len(), files.len());
        assert!(recording.truncated.is_empty());
        assert_eq!(recording.frames.len(), 4);
        assert_eq!(
            recording.frames[&3].lidar[0].data,
            heavy_frame(3.0, 700_000).lidar[0].data
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// A session that ends while its last frames still wait in the queue keeps them: the
    /// writer ends the file at the session's `Close`, behind them, not at a flush that
    /// sees the session gone first. Under load a CI run lost a session's last three
    /// frames so, uncounted; here the flush is put in that place by hand. With a queue so
    /// full that it refuses the `Close` (capacity 3), the flushes end the file, but not
    /// the first one after the end, which comes before the writer has read the frames.
    #[test]
    fn frames_still_queued_when_the_session_ends_are_kept() {
        for (id, capacity) in [("queued", 64), ("refused", 3)] {
            let (recording, open_after_flushes) = end_with_three_frames_queued(id, capacity);
            assert!(recording.truncated.is_empty(), "{id}");
            assert_eq!(recording.frames.len(), 3, "{id}");
            assert_eq!(open_after_flushes, 0, "{id}");
        }
    }

    /// A session sends three frames into a queue of `capacity` and ends; a flush comes
    /// before the writer reads them, then a drain and a second flush. Returns the finished
    /// recording and how many files were still open after the second flush.
    fn end_with_three_frames_queued(id: &str, capacity: usize) -> (Recording, usize) {
        let dir = scratch(id);
        std::fs::create_dir_all(&dir).unwrap();
        let (tx, rx) = std::sync::mpsc::sync_channel(capacity);
        let mut writer = Writer::new(dir.clone(), &config(&dir), RecorderMetrics::default());
        let drain = |writer: &mut Writer| {
            while let Ok((key, command)) = rx.try_recv() {
                writer.handle(key, command);
            }
        };
        let session = SessionRecording {
            key: 0,
            tx,
            shared: Arc::new(Shared::default()),
            dropped_metric: Counter::default(),
        };
        session.send(Command::Open(
            Box::new(header(id, 1)),
            session.shared.clone(),
        ));
        drain(&mut writer);
        for k in 0..3 {
            session.frame(k, heavy_frame(k as f64, 1_000), step(k));
        }
        assert_eq!(session.dropped(), 0);
        drop(session);
        writer.flush_all();
        drain(&mut writer);
        writer.flush_all();
        let open_after_flushes = writer.files.len();
        writer.finish_all();
        let recording = Recording::read(&dir.join(format!("{id}-1.mcap"))).unwrap();
        let _ = std::fs::remove_dir_all(&dir);
        (recording, open_after_flushes)
    }

    #[test]
    fn past_the_directory_cap_the_oldest_finished_files_go_first() {
        let dir = scratch("cap");
        let metrics = RecorderMetrics::default();
        let recorder = Recorder::start(
            &RecordingConfig {
                max_dir_mib: 2,
                ..config(&dir)
            },
            metrics.clone(),
        )
        .unwrap();
        for (k, id) in ["a", "b", "c", "d"].into_iter().enumerate() {
            let session = recorder.open(header(id, k as u64));
            session.frame(0, heavy_frame(0.0, 800_000), step(0));
            drop(session);
            std::thread::sleep(Duration::from_millis(100));
        }
        recorder.finish(Duration::from_secs(5));
        let names: Vec<String> = mcap_files(&dir)
            .iter()
            .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        assert!(metrics.removed.get() >= 1, "{names:?}");
        assert!(
            !names.contains(&"a-0.mcap".to_string()),
            "the oldest went: {names:?}"
        );
        assert!(
            names.contains(&"d-3.mcap".to_string()),
            "the newest stays: {names:?}"
        );
        let total: u64 = mcap_files(&dir)
            .iter()
            .map(|p| std::fs::metadata(p).unwrap().len())
            .sum();
        // The last file is finished after the last check: at most one over the cap.
        assert!(total <= 3 << 20, "{total} bytes");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn records_the_queue_cannot_hold_are_counted_and_the_file_says_incomplete() {
        let dir = scratch("drops");
        let metrics = RecorderMetrics::default();
        let recorder = Recorder::start(
            &RecordingConfig {
                queue: 1,
                ..config(&dir)
            },
            metrics.clone(),
        )
        .unwrap();
        let session = recorder.open(header("drops", 7));
        // The writer is busy with this while the events come.
        session.frame(0, heavy_frame(0.0, 2_000_000), step(0));
        for k in 0..2_000 {
            session.event(Event::Skipped { count: k });
        }
        let dropped = session.dropped();
        assert!(dropped > 0);
        assert_eq!(metrics.dropped.get(), dropped);
        drop(session);
        recorder.finish(Duration::from_secs(5));
        let path = dir.join("drops-7.mcap");
        let recording = Recording::read(&path).unwrap();
        assert_eq!(recording.dropped, dropped);
        assert!(
            recording
                .events
                .contains(&Event::Dropped { count: dropped })
        );
        let buf = std::fs::read(&path).unwrap();
        let summary = mcap::Summary::read(&buf).unwrap().unwrap();
        let meta = mcap::read::metadata(&buf, &summary.metadata_indexes[0]).unwrap();
        assert_eq!(meta.metadata["complete"], "false");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
