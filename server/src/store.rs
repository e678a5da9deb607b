//! The durable log: every session and every accepted observation, in an embedded SQLite database.
//!
//! An observation is in the log (committed) before its answer goes out; on start the server rebuilds
//! every session by replaying its log through the (deterministic) filter, from the session's latest
//! memory snapshot on, so that restart time stays bounded however long a session runs.
//!
//! fsync policy: the database runs in WAL mode. With [`Durability::Process`] (the default,
//! `synchronous=NORMAL`) a commit survives the server process dying at any point (kill -9, a panic,
//! OOM); a power cut or kernel crash may lose the last commits. [`Durability::Power`]
//! (`synchronous=FULL`, `--fsync always`) syncs every commit to disk: survives power loss, at the price
//! of one fsync per request.
//!
//! Checkpoints (copying the WAL back into the database) run on a thread of their own, not inside a
//! request's commit: SQLite's automatic checkpoint made every ~1,300th request wait for a 4 MB copy
//! and three fsyncs (40-50 ms, under the lock every request needs), which was the server's latency
//! tail (docs/BENCHMARKS.md). See [`Checkpointer`].

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use obm_models::OnFile;

use crate::error::{Error, Result};
use rusqlite::{Connection, OptionalExtension, params};

/// How hard a commit is pushed to disk (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Durability {
    #[default]
    Process,
    Power,
}

pub struct Store {
    /// Declared first so that it is dropped first: its last round runs before the connection closes.
    _checkpointer: Checkpointer,
    conn: Arc<Mutex<Connection>>,
}

/// How often the WAL is copied back into the database.
const CHECKPOINT_EVERY: Duration = Duration::from_millis(250);

/// The thread that checkpoints the WAL, with a connection of its own. Each round first copies what
/// the WAL holds without blocking anyone (a passive checkpoint, while requests keep committing), then
/// takes the store's lock for the few frames committed meanwhile, so that the checkpoint is complete
/// and the next commit starts the WAL over (the WAL stays bounded under continuous load).
///
/// With [`Durability::Process`] the checkpointer's own connection does not fsync: its copies reach
/// the OS's page cache, which outlives the process. With [`Durability::Power`] it syncs, off the
/// request path for the first, large part of each round.
struct Checkpointer {
    stop: mpsc::Sender<()>,
    thread: Option<std::thread::JoinHandle<()>>,
    /// Rounds completed without an error (what a test waits on instead of sleeping).
    #[cfg_attr(not(test), allow(dead_code))]
    rounds: Arc<AtomicU64>,
}

impl Checkpointer {
    fn start(path: PathBuf, durability: Durability, writer: Arc<Mutex<Connection>>) -> Result<Checkpointer> {
        let conn = Connection::open(&path).on_file("open the database", &path)?;
        conn.pragma_update(None, "synchronous", if durability == Durability::Power { "FULL" } else { "OFF" })?;
        let checkpoint = |conn: &Connection| conn.query_row("PRAGMA wal_checkpoint(PASSIVE)", [], |_| Ok(()));
        let (stop, stopped) = mpsc::channel::<()>();
        let rounds = Arc::new(AtomicU64::new(0));
        let counted = rounds.clone();
        let thread = std::thread::Builder::new()
            .name("obm-checkpoint".into())
            .spawn(move || {
                loop {
                    let last = !matches!(stopped.recv_timeout(CHECKPOINT_EVERY), Err(RecvTimeoutError::Timeout));
                    let round = checkpoint(&conn).and_then(|_| {
                        let _no_commits = writer.lock().unwrap_or_else(|p| p.into_inner());
                        checkpoint(&conn)
                    });
                    if round.is_ok() {
                        counted.fetch_add(1, Ordering::Release);
                    }
                    if let Err(e) = round {
                        tracing::warn!("checkpointing {} failed (retrying): {e:#}", path.display());
                    }
                    if last {
                        break;
                    }
                }
            })
            .map_err(|cause| Error::Io { what: "cannot start the checkpoint thread", cause })?;
        Ok(Checkpointer { stop, thread: Some(thread), rounds })
    }
}

impl Drop for Checkpointer {
    /// One last round, then the thread ends.
    fn drop(&mut self) {
        let _ = self.stop.send(());
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// A session as stored: its id and its creation request (JSON).
#[derive(Debug, Clone, PartialEq)]
pub struct StoredSession {
    pub id: String,
    pub spec: String,
}

impl Store {
    pub fn open(path: &Path, durability: Durability) -> Result<Store> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).on_file("create", dir)?;
        }
        let conn = Connection::open(path).on_file("open the database", path)?;
        let sync = match durability {
            Durability::Process => "NORMAL",
            Durability::Power => "FULL",
        };
        conn.pragma_update(None, "journal_mode", "WAL")?;
        conn.pragma_update(None, "synchronous", sync)?;
        // Checkpoints are the checkpointer thread's (module docs), never a commit's.
        conn.pragma_update(None, "wal_autocheckpoint", 0)?;
        conn.pragma_update(None, "foreign_keys", "ON")?;
        conn.execute_batch(
            "CREATE TABLE IF NOT EXISTS sessions (
                 id TEXT PRIMARY KEY,
                 spec TEXT NOT NULL,
                 created_at INTEGER NOT NULL
             );
             CREATE TABLE IF NOT EXISTS observations (
                 session TEXT NOT NULL REFERENCES sessions(id) ON DELETE CASCADE,
                 seq INTEGER NOT NULL,
                 obs TEXT NOT NULL,
                 PRIMARY KEY (session, seq)
             ) WITHOUT ROWID;
             CREATE TABLE IF NOT EXISTS snapshots (
                 session TEXT PRIMARY KEY REFERENCES sessions(id) ON DELETE CASCADE,
                 seq INTEGER NOT NULL,
                 memory TEXT NOT NULL
             );",
        )
        .on_file("create the tables of", path)?;
        let conn = Arc::new(Mutex::new(conn));
        let checkpointer = Checkpointer::start(path.to_path_buf(), durability, conn.clone())?;
        Ok(Store { _checkpointer: checkpointer, conn })
    }

    fn conn(&self) -> std::sync::MutexGuard<'_, Connection> {
        // A panic while holding the connection cannot leave a transaction half-done (rusqlite rolls
        // back on drop), so a poisoned lock is still a good connection.
        self.conn.lock().unwrap_or_else(|p| p.into_inner())
    }

    pub fn create_session(&self, id: &str, spec: &str) -> Result<()> {
        let now = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0);
        self.conn()
            .execute("INSERT INTO sessions (id, spec, created_at) VALUES (?1, ?2, ?3)", params![id, spec, now])?;
        Ok(())
    }

    pub fn delete_session(&self, id: &str) -> Result<bool> {
        Ok(self.conn().execute("DELETE FROM sessions WHERE id = ?1", params![id])? > 0)
    }

    /// Appends observations `first_seq..` of a session in one transaction: all or nothing.
    pub fn append(&self, id: &str, first_seq: u64, observations: &[String]) -> Result<()> {
        let mut conn = self.conn();
        let tx = conn.transaction()?;
        {
            let mut insert = tx.prepare_cached("INSERT INTO observations (session, seq, obs) VALUES (?1, ?2, ?3)")?;
            for (i, obs) in observations.iter().enumerate() {
                insert.execute(params![id, first_seq + i as u64, obs])?;
            }
        }
        tx.commit()?;
        Ok(())
    }

    /// Every stored session, oldest first.
    pub fn sessions(&self) -> Result<Vec<StoredSession>> {
        let conn = self.conn();
        let mut q = conn.prepare("SELECT id, spec FROM sessions ORDER BY created_at, id")?;
        let rows = q.query_map([], |r| Ok(StoredSession { id: r.get(0)?, spec: r.get(1)? }))?;
        Ok(rows.collect::<rusqlite::Result<_>>()?)
    }

    /// A session's observations from `seq` on, in order.
    pub fn observations(&self, id: &str, from_seq: u64) -> Result<Vec<String>> {
        let conn = self.conn();
        let mut q = conn.prepare("SELECT obs FROM observations WHERE session = ?1 AND seq >= ?2 ORDER BY seq")?;
        let rows = q.query_map(params![id, from_seq], |r| r.get(0))?;
        Ok(rows.collect::<rusqlite::Result<_>>()?)
    }

    pub fn observation_count(&self, id: &str) -> Result<u64> {
        Ok(self.conn().query_row("SELECT COUNT(*) FROM observations WHERE session = ?1", params![id], |r| r.get(0))?)
    }

    /// Stores the memory after the first `seq` observations (replacing the previous snapshot).
    pub fn save_snapshot(&self, id: &str, seq: u64, memory: &str) -> Result<()> {
        self.conn().execute(
            "INSERT INTO snapshots (session, seq, memory) VALUES (?1, ?2, ?3)
             ON CONFLICT(session) DO UPDATE SET seq = excluded.seq, memory = excluded.memory",
            params![id, seq, memory],
        )?;
        Ok(())
    }

    /// The latest snapshot of a session: (observations it covers, the memory).
    pub fn snapshot(&self, id: &str) -> Result<Option<(u64, String)>> {
        Ok(self
            .conn()
            .query_row("SELECT seq, memory FROM snapshots WHERE session = ?1", params![id], |r| {
                Ok((r.get(0)?, r.get(1)?))
            })
            .optional()?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_log_survives_reopening_and_deletes_cascade() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("obm.sqlite3");
        {
            let store = Store::open(&path, Durability::Process).unwrap();
            store.create_session("a", "{}").unwrap();
            store.append("a", 0, &["x".into(), "y".into()]).unwrap();
            store.append("a", 2, &["z".into()]).unwrap();
            // A batch that reuses a sequence number fails as a whole.
            assert!(store.append("a", 2, &["w".into(), "v".into()]).is_err());
            store.save_snapshot("a", 2, "m2").unwrap();
        }
        let store = Store::open(&path, Durability::Process).unwrap();
        assert_eq!(store.sessions().unwrap(), vec![StoredSession { id: "a".into(), spec: "{}".into() }]);
        assert_eq!(store.observations("a", 0).unwrap(), vec!["x", "y", "z"]);
        assert_eq!(store.observations("a", 2).unwrap(), vec!["z"]);
        assert_eq!(store.snapshot("a").unwrap(), Some((2, "m2".into())));
        assert!(store.delete_session("a").unwrap());
        assert_eq!(store.observation_count("a").unwrap(), 0);
        assert_eq!(store.snapshot("a").unwrap(), None);
    }

    /// The WAL is checkpointed by the checkpointer's thread (SQLite's own checkpoints are off, see
    /// the module docs) and started over at the next commit: it holds that commit's frames only.
    #[test]
    fn the_checkpointer_keeps_the_wal_short() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(&dir.path().join("obm.sqlite3"), Durability::Process).unwrap();
        store.create_session("a", "{}").unwrap();
        let row = "x".repeat(4096);
        for seq in 0..2000 {
            store.append("a", seq, std::slice::from_ref(&row)).unwrap();
        }
        // Two whole rounds after the last append (the first may have begun before it), waited for
        // with a deadline rather than slept for.
        let rounds = &store._checkpointer.rounds;
        let target = rounds.load(Ordering::Acquire) + 2;
        let deadline = std::time::Instant::now() + 40 * CHECKPOINT_EVERY;
        while rounds.load(Ordering::Acquire) < target {
            assert!(std::time::Instant::now() < deadline, "the checkpointer ran no two rounds in 10 s");
            std::thread::sleep(CHECKPOINT_EVERY / 10);
        }
        store.append("a", 2000, std::slice::from_ref(&row)).unwrap();
        // (busy, frames in the WAL, frames checkpointed), asked without changing anything.
        let (busy, frames): (i64, i64) =
            store.conn().query_row("PRAGMA wal_checkpoint(PASSIVE)", [], |r| Ok((r.get(0)?, r.get(1)?))).unwrap();
        assert_eq!(busy, 0);
        assert!(frames < 50, "the WAL holds {frames} frames after 2,001 commits of 4 KB");
        assert_eq!(store.observation_count("a").unwrap(), 2001);
    }
}
