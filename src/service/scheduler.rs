//! The planning threads and the order they take work in: one queue per client, served
//! round robin, and no client on more than its share of the threads, so that one client's
//! load cannot hold every thread while another client's frame waits.

use std::collections::{HashMap, VecDeque};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;

type Job = Box<dyn FnOnce() + Send + 'static>;

/// Work queued and running for one client.
struct ClientQueue {
    jobs: VecDeque<Job>,
    running: usize,
    /// Most of its jobs running at once.
    share: usize,
}

#[derive(Default)]
struct Queues {
    clients: HashMap<Arc<str>, ClientQueue>,
    /// Clients with work, in the order they are next served.
    ring: VecDeque<Arc<str>>,
    queued: usize,
    stopping: bool,
}

impl Queues {
    /// The next job a thread may take: from the first client in the ring with work and
    /// below its share of running jobs; that client goes to the back of the ring.
    fn next(&mut self) -> Option<(Arc<str>, Job)> {
        let at = self.ring.iter().position(|c| {
            self.clients
                .get(c)
                .is_some_and(|q| !q.jobs.is_empty() && q.running < q.share)
        })?;
        let client = self.ring.remove(at)?;
        let queue = self.clients.get_mut(&client)?;
        let job = queue.jobs.pop_front()?;
        queue.running += 1;
        self.queued -= 1;
        self.ring.push_back(client.clone());
        Some((client, job))
    }

    /// A job of `client` has finished; a client with nothing left leaves the ring.
    fn finished(&mut self, client: &Arc<str>) {
        let idle = match self.clients.get_mut(client) {
            Some(q) => {
                q.running = q.running.saturating_sub(1);
                q.jobs.is_empty() && q.running == 0
            }
            None => false,
        };
        if idle {
            self.clients.remove(client);
            self.ring.retain(|c| c != client);
        }
    }
}

struct Shared {
    queues: Mutex<Queues>,
    wake: Condvar,
    /// Most jobs of one client running at once.
    share: usize,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, Queues> {
        self.queues.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// The planning pool: `threads` threads taking jobs from per-client queues in round robin.
pub struct FairScheduler {
    shared: Arc<Shared>,
    threads: Vec<JoinHandle<()>>,
}

impl FairScheduler {
    /// `threads` planning threads (at least one); no client runs more than `share` jobs at
    /// once (clamped to `1..=threads`).
    pub fn new(threads: usize, share: usize) -> std::io::Result<Self> {
        let threads = threads.max(1);
        let shared = Arc::new(Shared {
            queues: Mutex::new(Queues::default()),
            wake: Condvar::new(),
            share: share.clamp(1, threads),
        });
        let handles = (0..threads)
            .map(|i| {
                let shared = shared.clone();
                std::thread::Builder::new()
                    .name(format!("rowguard-plan-{i}"))
                    .spawn(move || work(&shared))
            })
            .collect::<std::io::Result<Vec<_>>>()?;
        Ok(FairScheduler {
            shared,
            threads: handles,
        })
    }

    /// Queues `job` behind `client`'s earlier jobs.
    pub fn submit(&self, client: &Arc<str>, job: impl FnOnce() + Send + 'static) {
        self.submit_within(client, self.shared.share, job);
    }

    /// Queues `job` behind `client`'s earlier jobs, `client` running at most `share` at
    /// once (and never more than the pool's share).
    pub fn submit_within(
        &self,
        client: &Arc<str>,
        share: usize,
        job: impl FnOnce() + Send + 'static,
    ) {
        let share = share.clamp(1, self.shared.share);
        let mut q = self.shared.lock();
        if q.stopping {
            return;
        }
        let queue = q.clients.entry(client.clone()).or_insert(ClientQueue {
            jobs: VecDeque::new(),
            running: 0,
            share,
        });
        let was_idle = queue.jobs.is_empty() && queue.running == 0;
        queue.jobs.push_back(Box::new(job));
        if was_idle {
            q.ring.push_back(client.clone());
        }
        q.queued += 1;
        drop(q);
        self.shared.wake.notify_one();
    }

    /// Jobs waiting for a thread.
    #[cfg(test)]
    fn queued(&self) -> usize {
        self.shared.lock().queued
    }

    /// Threads in the pool.
    pub fn threads(&self) -> usize {
        self.threads.len()
    }
}

impl Drop for FairScheduler {
    /// Drops the queued jobs (their callers see the job lost) and lets each thread finish
    /// the job it is in.
    fn drop(&mut self) {
        let dropped: Vec<Job> = {
            let mut q = self.shared.lock();
            q.stopping = true;
            q.ring.clear();
            q.clients
                .values_mut()
                .flat_map(|c| c.jobs.drain(..))
                .collect()
        };
        drop(dropped);
        self.shared.wake.notify_all();
        for t in self.threads.drain(..) {
            // A thread dropping the last handle to the core would join itself.
            if t.thread().id() != std::thread::current().id() {
                let _ = t.join();
            }
        }
    }
}

fn work(shared: &Shared) {
    let mut q = shared.lock();
    loop {
        if q.stopping {
            return;
        }
        let Some((client, job)) = q.next() else {
            q = shared.wake.wait(q).unwrap_or_else(|e| e.into_inner());
            continue;
        };
        drop(q);
        // A job that panics loses its own answer (its caller sees the job lost), not the
        // thread.
        let _ = std::panic::catch_unwind(std::panic::AssertUnwindSafe(job));
        q = shared.lock();
        q.finished(&client);
        // A client below its share again may have work another thread can take.
        shared.wake.notify_all();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::mpsc;
    use std::time::Duration;

    #[test]
    fn a_client_with_a_long_queue_does_not_hold_every_thread() {
        let pool = FairScheduler::new(2, 1).unwrap();
        let heavy: Arc<str> = "heavy".into();
        let light: Arc<str> = "light".into();
        let (release, gate) = mpsc::channel::<()>();
        let gate = Arc::new(Mutex::new(gate));
        for _ in 0..10 {
            let gate = gate.clone();
            pool.submit(&heavy, move || {
                let _ = gate.lock().unwrap().recv_timeout(Duration::from_secs(10));
            });
        }
        // The heavy client holds one thread (its share); the light client's job runs on
        // the other at once, behind nine queued heavy jobs.
        let (done, answered) = mpsc::channel();
        pool.submit(&light, move || done.send(()).unwrap());
        assert!(answered.recv_timeout(Duration::from_secs(5)).is_ok());
        assert_eq!(pool.queued(), 9);
        for _ in 0..10 {
            release.send(()).unwrap();
        }
    }

    #[test]
    fn clients_are_served_in_turn() {
        let pool = FairScheduler::new(1, 1).unwrap();
        let (a, b): (Arc<str>, Arc<str>) = ("a".into(), "b".into());
        let order = Arc::new(Mutex::new(Vec::new()));
        let (hold, wait) = mpsc::channel::<()>();
        let (started, running) = mpsc::channel::<()>();
        // Hold the one thread while the queues fill.
        pool.submit(&a, move || {
            started.send(()).unwrap();
            let _ = wait.recv_timeout(Duration::from_secs(10));
        });
        running.recv_timeout(Duration::from_secs(5)).unwrap();
        for i in 0..3 {
            for c in [&a, &b] {
                let (order, name) = (order.clone(), c.to_string());
                pool.submit(c, move || order.lock().unwrap().push(format!("{name}{i}")));
            }
        }
        hold.send(()).unwrap();
        let (done, finished) = mpsc::channel();
        pool.submit(&b, move || done.send(()).unwrap());
        finished.recv_timeout(Duration::from_secs(5)).unwrap();
        // a was first in the ring (its holding job), b joined behind it; they alternate.
        assert_eq!(*order.lock().unwrap(), ["a0", "b0", "a1", "b1", "a2", "b2"]);
    }

    #[test]
    fn a_queue_with_a_smaller_share_leaves_a_thread_free() {
        let pool = FairScheduler::new(2, 2).unwrap();
        let builds: Arc<str> = "c/builds".into();
        let frames: Arc<str> = "c".into();
        let (release, gate) = mpsc::channel::<()>();
        let gate = Arc::new(Mutex::new(gate));
        for _ in 0..4 {
            let gate = gate.clone();
            pool.submit_within(&builds, 1, move || {
                let _ = gate.lock().unwrap().recv_timeout(Duration::from_secs(10));
            });
        }
        let (done, answered) = mpsc::channel();
        pool.submit(&frames, move || done.send(()).unwrap());
        assert!(answered.recv_timeout(Duration::from_secs(5)).is_ok());
        assert_eq!(pool.queued(), 3);
        for _ in 0..4 {
            release.send(()).unwrap();
        }
    }

    #[test]
    fn a_panicking_job_keeps_its_thread() {
        let pool = FairScheduler::new(1, 1).unwrap();
        let c: Arc<str> = "c".into();
        pool.submit(&c, || panic!("job fails"));
        let (done, answered) = mpsc::channel();
        pool.submit(&c, move || done.send(()).unwrap());
        assert!(answered.recv_timeout(Duration::from_secs(5)).is_ok());
    }
}
