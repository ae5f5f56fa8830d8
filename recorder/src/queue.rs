//! Between the polling side and the file: a bounded queue (by bytes) to a writer thread that
//! owns the [`McapSink`]. A message that would take the queue past its capacity is dropped
//! and counted per channel; the poll never waits for the disk or the compressor.

use crate::sink::{ChannelId, McapSink, SinkError};
use crate::taps::{Derived, SinkWrite};
use std::io::{Seek, Write};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TrySendError};
use std::sync::Arc;
use std::thread::JoinHandle;

/// Messages in flight at most, whatever their size (the byte capacity is the real bound).
const QUEUE_MESSAGES: usize = 65_536;

/// One message on its way to the file.
#[derive(Debug)]
struct Queued {
    channel: ChannelId,
    log_time_ns: u64,
    publish_time_ns: u64,
    data: Vec<u8>,
    derived: Option<Derived>,
}

/// The polling side of the queue.
#[derive(Debug)]
pub struct QueueSink {
    tx: SyncSender<Queued>,
    in_flight_bytes: Arc<AtomicUsize>,
    capacity_bytes: usize,
    dropped: Vec<u64>,
}

/// The writer thread.
#[derive(Debug)]
pub struct WriterThread {
    handle: JoinHandle<Result<Vec<(String, u64)>, SinkError>>,
}

/// Starts the writer thread on `sink`, holding at most `capacity_bytes` of messages; each
/// message written is also handed to `live` (the WebSocket view), if any.
pub fn start<W: Write + Seek + Send + 'static>(
    sink: McapSink<W>,
    capacity_bytes: usize,
    live: Option<crate::live::LiveView>,
) -> Result<(QueueSink, WriterThread), SinkError> {
    let (tx, rx) = sync_channel(QUEUE_MESSAGES);
    let in_flight_bytes = Arc::new(AtomicUsize::new(0));
    let channels = sink.counts().len();
    let flight = Arc::clone(&in_flight_bytes);
    let handle = std::thread::Builder::new()
        .name("mcap-writer".into())
        .spawn(move || write_all(sink, rx, &flight, live))
        .map_err(|e| SinkError::Start(format!("cannot start the writer thread: {e}")))?;
    Ok((
        QueueSink {
            tx,
            in_flight_bytes,
            capacity_bytes,
            dropped: vec![0; channels],
        },
        WriterThread { handle },
    ))
}

fn write_all<W: Write + Seek>(
    mut sink: McapSink<W>,
    rx: Receiver<Queued>,
    in_flight_bytes: &AtomicUsize,
    live: Option<crate::live::LiveView>,
) -> Result<Vec<(String, u64)>, SinkError> {
    // until the polling side hangs up (then every queued message has been received)
    for q in rx {
        let r = write_one(&mut sink, &q, live.as_ref());
        in_flight_bytes.fetch_sub(q.data.len(), Ordering::AcqRel);
        r?;
    }
    let counts = sink.counts();
    sink.finish()?;
    Ok(counts)
}

/// Writes `q` and the JSON messages derived from it (encoded here, off the poll).
fn write_one<W: Write + Seek>(
    sink: &mut McapSink<W>,
    q: &Queued,
    live: Option<&crate::live::LiveView>,
) -> Result<(), SinkError> {
    let mut one = |channel: ChannelId, data: &[u8]| {
        let r = sink.write(channel, q.log_time_ns, q.publish_time_ns, data);
        if let Some(l) = live {
            l.log(channel, q.log_time_ns, data);
        }
        r
    };
    one(q.channel, &q.data)?;
    if let Some(d) = &q.derived {
        for (channel, json) in d.derive(&q.data)? {
            one(channel, &json)?;
        }
    }
    Ok(())
}

impl QueueSink {
    /// Messages dropped per channel (in the order the channels were added) because the queue
    /// was full.
    pub fn dropped(&self) -> &[u64] {
        &self.dropped
    }

    fn count_drop(&mut self, channel: ChannelId) {
        if let Some(d) = self.dropped.get_mut(channel.index()) {
            *d += 1;
        }
    }
}

impl SinkWrite for QueueSink {
    fn write_message(
        &mut self,
        channel: ChannelId,
        log_time_ns: u64,
        publish_time_ns: u64,
        data: Vec<u8>,
        derived: Option<Derived>,
    ) -> Result<(), SinkError> {
        let len = data.len();
        let held = self.in_flight_bytes.load(Ordering::Acquire);
        if held.saturating_add(len) > self.capacity_bytes {
            self.count_drop(channel);
            return Ok(());
        }
        self.in_flight_bytes.fetch_add(len, Ordering::AcqRel);
        let q = Queued {
            channel,
            log_time_ns,
            publish_time_ns,
            data,
            derived,
        };
        match self.tx.try_send(q) {
            Ok(()) => Ok(()),
            Err(TrySendError::Full(_)) => {
                self.in_flight_bytes.fetch_sub(len, Ordering::AcqRel);
                self.count_drop(channel);
                Ok(())
            }
            Err(TrySendError::Disconnected(_)) => Err(SinkError::Write {
                topic: format!("channel {}", channel.index()),
                reason: "the writer thread has stopped (an earlier write failed; see its error at the end)".into(),
            }),
        }
    }
}

impl WriterThread {
    /// Waits for the writer to write what was queued and close the file (the polling side must
    /// have been dropped first). Returns the messages written per channel (topic, count).
    pub fn finish(self) -> Result<Vec<(String, u64)>, SinkError> {
        self.handle
            .join()
            .map_err(|_| SinkError::Finish("the writer thread panicked".into()))?
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sink::SinkOptions;
    use std::io::Cursor;

    /// Past the capacity a message is dropped and counted, not queued; what was queued is
    /// written when the polling side hangs up.
    #[test]
    fn a_full_queue_counts_its_drops_and_the_rest_is_written() {
        let mut sink =
            McapSink::create(Cursor::new(Vec::new()), SinkOptions::default()).expect("sink");
        let a = sink.add_raw_channel("a", "exc::v6::A", 100, 4).expect("a");
        let b = sink.add_raw_channel("b", "exc::v6::B", 100, 4).expect("b");
        // a writer that cannot keep up: capacity 0 drops everything but empty messages
        let (mut q, w) = start(sink, 0, None).expect("start");
        q.write_message(a, 1, 1, vec![1; 10], None).expect("a");
        q.write_message(b, 2, 2, Vec::new(), None).expect("b");
        assert_eq!(q.dropped(), [1, 0]);
        drop(q);
        let written = w.finish().expect("finish");
        assert_eq!(written, [("a".to_string(), 0), ("b".to_string(), 1)]);
    }

    /// A view that writes the length of what it was given.
    #[derive(Debug)]
    struct LengthView(ChannelId);

    impl crate::taps::DeriveJson for LengthView {
        fn derive(&self, used: &[u8]) -> Result<Vec<(ChannelId, Vec<u8>)>, SinkError> {
            Ok(vec![(
                self.0,
                format!("{{\"n\":{}}}", used.len()).into_bytes(),
            )])
        }
    }

    /// A queued message's views are written by the writer thread after it, once per message.
    #[test]
    fn the_writer_writes_each_message_and_its_views() {
        let mut sink =
            McapSink::create(Cursor::new(Vec::new()), SinkOptions::default()).expect("sink");
        let a = sink.add_raw_channel("a", "exc::v6::A", 100, 4).expect("a");
        let j = sink
            .add_json_channel("/a", "exc.Length", "{}")
            .expect("json");
        let view: Derived = std::sync::Arc::new(LengthView(j));
        let (mut q, w) = start(sink, 1 << 20, None).expect("start");
        q.write_message(a, 1, 1, vec![7; 10], Some(view.clone()))
            .expect("first");
        q.write_message(a, 2, 2, vec![7; 3], Some(view))
            .expect("second");
        drop(q);
        let written = w.finish().expect("finish");
        assert_eq!(written, [("a".to_string(), 2), ("/a".to_string(), 2)]);
    }
}
