//! The store test-suite: every test runs against both implementations of `Store`, the embedded
//! SQLite one and the PostgreSQL one (on a real server these tests start; see
//! `tests/common/postgres.rs`). Each test gets a database of its own.

#[path = "../common/postgres.rs"]
#[allow(dead_code)]
mod pg_server;

use pdc_gains::store::{
    AuditAction, AuditEvent, PostgresStore, ProfileEntry, SqliteStore, Store, StoredTable, Summary, Svg,
    Written,
};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Barrier, OnceLock};

/// Opens a new handle on the test's database (a second handle is another "replica").
type Open = Box<dyn Fn() -> Box<dyn Store> + Send + Sync>;

/// One server for the whole binary, stopped (and its directory removed) at exit: statics are
/// not dropped.
fn server() -> Option<&'static pg_server::Postgres> {
    static SERVER: OnceLock<Option<pg_server::Postgres>> = OnceLock::new();
    extern "C" fn stop_at_exit() {
        if let Some(Some(pg)) = SERVER.get() {
            pg.stop_and_remove();
        }
    }
    SERVER
        .get_or_init(|| {
            let pg = pg_server::Postgres::start();
            // SAFETY: registers a plain function with no preconditions.
            unsafe { libc::atexit(stop_at_exit) };
            pg
        })
        .as_ref()
}

/// Runs SQL on the test's database over a connection of its own, past the store (what a
/// careless operator or a bug elsewhere could do); the database's error text when it fails.
type Raw = Box<dyn Fn(&str) -> Result<(), String> + Send + Sync>;

fn sqlite() -> (Open, tempfile::TempDir) {
    let (open, _, dir) = sqlite_raw();
    (open, dir)
}

fn sqlite_raw() -> (Open, Raw, tempfile::TempDir) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("db.sqlite");
    let raw_path = path.clone();
    let raw: Raw = Box::new(move |sql| {
        let conn = rusqlite::Connection::open(&raw_path).map_err(|e| e.to_string())?;
        conn.execute_batch(sql).map_err(|e| e.to_string())
    });
    (Box::new(move || Box::new(SqliteStore::open(&path).unwrap()) as Box<dyn Store>), raw, dir)
}

fn postgres() -> Option<Open> {
    postgres_raw().map(|(open, _)| open)
}

fn postgres_raw() -> Option<(Open, Raw)> {
    static NEXT: AtomicUsize = AtomicUsize::new(0);
    let pg = server()?;
    let url = pg.create_database(&format!("suite_{}", NEXT.fetch_add(1, Ordering::SeqCst)));
    let raw_url = url.clone();
    let raw: Raw = Box::new(move |sql| postgres_execute(&raw_url, sql));
    Some((Box::new(move || Box::new(PostgresStore::connect(&url).unwrap()) as Box<dyn Store>), raw))
}

/// One statement batch over a fresh tokio-postgres connection.
fn postgres_execute(url: &str, sql: &str) -> Result<(), String> {
    let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
    runtime.block_on(async {
        let (client, connection) = tokio_postgres::connect(url, tokio_postgres::NoTls).await.unwrap();
        tokio::spawn(connection);
        client.batch_execute(sql).await.map_err(|e| match e.as_db_error() {
            Some(db) => db.message().to_string(),
            None => e.to_string(),
        })
    })
}

/// `#[test]`s for each backend from functions taking an [`Open`].
/// `#[test]`s for each backend from functions taking an [`Open`] and, after `raw:`, those taking
/// an [`Open`] and a [`Raw`].
macro_rules! suite {
    ($($name:ident),* $(,)?; raw: $($raw:ident),* $(,)?) => {
        mod sqlite {
            $(#[test] fn $name() { let (open, _dir) = super::sqlite(); super::$name(open) })*
            $(#[test] fn $raw() { let (open, raw, _dir) = super::sqlite_raw(); super::$raw(open, raw) })*
        }
        mod postgres {
            $(#[test] fn $name() { if let Some(open) = super::postgres() { super::$name(open) } })*
            $(#[test] fn $raw() { if let Some((open, raw)) = super::postgres_raw() { super::$raw(open, raw) } })*
        }
    };
}

suite!(
    tables_are_immutable_and_paged,
    reports_come_back_whole,
    a_write_outlives_the_store_that_made_it,
    profiles_follow_and_need_a_table,
    profiles_are_listed_in_name_order_and_paged,
    concurrent_creates_of_one_id_store_one_row_and_all_read_it,
    concurrent_profile_updates_keep_the_last_commit,
    key_ids_are_the_distinct_signers,
    infeasible_answers_are_remembered_per_version,
    a_sound_store_is_ready,
    stores_opened_at_once_on_a_new_database_all_work,
    the_trail_names_who_created_each_table_and_set_each_profile,
    a_profile_history_pages_in_order_with_its_previous_tables,
    concurrent_moves_of_one_profile_keep_an_unbroken_history,
    a_reader_following_the_trail_misses_no_concurrent_commit;
    raw: the_audit_trail_is_append_only,
    a_jws_of_its_table_is_kept_detached_and_comes_back_whole,
);

fn table(id: &str) -> StoredTable {
    StoredTable {
        id: id.into(),
        table_json: format!("{{\"id\":\"{id}\"}}"),
        jws: "a.b.c".into(),
        key_id: "k".into(),
        created_at: "2026-01-01T00:00:00Z".into(),
    }
}

fn ids(v: Vec<Summary>) -> Vec<String> {
    v.into_iter().map(|s| s.id).collect()
}

fn tables_are_immutable_and_paged(open: Open) {
    let store = open();
    assert_eq!(store.insert_table(&table("b"), "hb", None, "test").unwrap(), Written::Created);
    let mut other = table("b");
    other.table_json = "{\"x\":1}".into();
    other.jws = "d.e.f".into();
    assert_eq!(store.insert_table(&other, "hb", None, "test").unwrap(), Written::Existed);
    assert_eq!(store.table("b").unwrap().unwrap(), table("b"), "the first write is kept whole");
    store.insert_table(&table("a"), "ha", None, "test").unwrap();
    store.insert_table(&table("c"), "hc", None, "test").unwrap();
    assert_eq!(ids(store.list(None, 2).unwrap()), ["a", "b"]);
    assert_eq!(ids(store.list(Some("b"), 2).unwrap()), ["c"]);
    assert_eq!(ids(store.list(Some("c"), 2).unwrap()), Vec::<String>::new());
    assert_eq!(ids(store.list(Some("a\0z"), 5).unwrap()), ["b", "c"], "a NUL in the cursor is no error");
    let first = &store.list(None, 1).unwrap()[0];
    assert_eq!(
        (first.specification_hash.as_str(), first.key_id.as_str(), first.created_at.as_str()),
        ("ha", "k", "2026-01-01T00:00:00Z")
    );
    assert_eq!(store.table("missing").unwrap(), None);
}

fn reports_come_back_whole(open: Open) {
    let store = open();
    let svg: String = (0..2000).map(|i| format!("<line x1=\"{i}\" y1=\"{}\"/>", i % 37)).collect();
    let compressed = Svg::compress(&svg);
    store.insert_table(&table("a"), "h", Some(&compressed), "test").unwrap();
    store.insert_table(&table("b"), "h", None, "test").unwrap();
    let back = store.report("a").unwrap().unwrap().unwrap();
    assert_eq!(back, compressed);
    assert_eq!(back.plain().unwrap(), svg.as_bytes());
    assert_eq!(store.report("b").unwrap(), Some(None));
    assert_eq!(store.report("missing").unwrap(), None);
}

fn a_write_outlives_the_store_that_made_it(open: Open) {
    let store = open();
    store.insert_table(&table("a"), "h", None, "test").unwrap();
    store.put_profile("p", "a", "test").unwrap().unwrap();
    drop(store);
    let again = open();
    assert_eq!(again.table("a").unwrap(), Some(table("a")));
    assert_eq!(again.profile("p").unwrap().as_deref(), Some("a"));
}

fn time_of(stamp: &str) -> time::OffsetDateTime {
    time::OffsetDateTime::parse(stamp, &time::format_description::well_known::Rfc3339)
        .unwrap_or_else(|e| panic!("{stamp} is not RFC 3339: {e}"))
}

fn profiles_follow_and_need_a_table(open: Open) {
    let store = open();
    store.insert_table(&table("a"), "h", None, "test").unwrap();
    store.insert_table(&table("b"), "h", None, "test").unwrap();
    let (written, first) = store.put_profile("p", "a", "test").unwrap().unwrap();
    assert_eq!(written, Written::Created);
    let (written, second) = store.put_profile("p", "b", "test").unwrap().unwrap();
    assert_eq!(written, Written::Existed);
    assert!(time_of(&second) >= time_of(&first), "{second} before {first}");
    assert_eq!(time_of(&first).offset(), time::UtcOffset::UTC);
    assert_eq!(store.profile("p").unwrap().as_deref(), Some("b"));
    assert_eq!(store.put_profile("q", "missing", "test").unwrap(), None);
    assert_eq!(store.profile("q").unwrap(), None);
    assert_eq!(store.put_profile("p", "missing", "test").unwrap(), None);
    assert_eq!(store.profile("p").unwrap().as_deref(), Some("b"), "a refused update changes nothing");
}

/// Names are ordered bytewise on both backends (PostgreSQL's locale would put `a-c` after `ab`
/// under en_US), so a page's last name is a cursor that skips nothing and repeats nothing.
fn profiles_are_listed_in_name_order_and_paged(open: Open) {
    let store = open();
    assert_eq!(store.profiles(None, 10).unwrap(), Vec::new(), "no profiles yet");
    store.insert_table(&table("a"), "h", None, "test").unwrap();
    store.insert_table(&table("b"), "h", None, "test").unwrap();
    for (name, id) in [("ab", "a"), ("a-c", "b"), ("z9", "a"), ("a", "b"), ("0", "a")] {
        store.put_profile(name, id, "test").unwrap().unwrap();
    }
    let (_, moved_at) = store.put_profile("ab", "b", "test").unwrap().unwrap();
    let names = |v: Vec<ProfileEntry>| v.into_iter().map(|p| p.name).collect::<Vec<_>>();
    assert_eq!(names(store.profiles(None, 10).unwrap()), ["0", "a", "a-c", "ab", "z9"]);
    assert_eq!(names(store.profiles(None, 2).unwrap()), ["0", "a"]);
    assert_eq!(names(store.profiles(Some("a"), 2).unwrap()), ["a-c", "ab"]);
    assert_eq!(names(store.profiles(Some("ab"), 2).unwrap()), ["z9"]);
    assert_eq!(names(store.profiles(Some("z9"), 2).unwrap()), Vec::<String>::new());
    assert_eq!(
        names(store.profiles(Some("a\0z"), 2).unwrap()),
        ["a-c", "ab"],
        "a NUL in the cursor is no error"
    );
    let ab = store.profiles(Some("a-c"), 1).unwrap().remove(0);
    assert_eq!(
        ab,
        ProfileEntry { name: "ab".into(), table_id: "b".into(), updated_at: moved_at },
        "the current pointer"
    );
}

/// Two "replicas" (handles) and eight threads create one id with different bytes at once: one
/// write creates it, every other finds it, and all read back the same bytes.
fn concurrent_creates_of_one_id_store_one_row_and_all_read_it(open: Open) {
    let stores: Vec<Arc<dyn Store>> = vec![Arc::from(open()), Arc::from(open())];
    for round in 0..5 {
        let id = format!("t{round}");
        let barrier = Arc::new(Barrier::new(8));
        let threads: Vec<_> = (0..8)
            .map(|i| {
                let (store, barrier, id) = (Arc::clone(&stores[i % 2]), Arc::clone(&barrier), id.clone());
                std::thread::spawn(move || {
                    let mut mine = table(&id);
                    mine.created_at = format!("2026-01-01T00:00:0{i}Z");
                    barrier.wait();
                    let written = store.insert_table(&mine, "h", None, "test").unwrap();
                    (written, mine, store.table(&id).unwrap().unwrap())
                })
            })
            .collect();
        let results: Vec<_> = threads.into_iter().map(|t| t.join().unwrap()).collect();
        let created: Vec<_> = results.iter().filter(|(w, _, _)| *w == Written::Created).collect();
        assert_eq!(created.len(), 1, "round {round}: exactly one write creates the row");
        for (_, _, read) in &results {
            assert_eq!(read, &created[0].1, "round {round}: everyone reads the row that was stored");
        }
        assert_eq!(stores[1].list(None, 100).unwrap().len(), round + 1, "one row per id");
    }
}

/// Concurrent updates of one profile from two handles: the one kept is the one with the latest
/// `updated_at` (the stamp is taken under the lock the commit releases).
fn concurrent_profile_updates_keep_the_last_commit(open: Open) {
    let stores: Vec<Arc<dyn Store>> = vec![Arc::from(open()), Arc::from(open())];
    for id in ["a", "b", "c", "d"] {
        stores[0].insert_table(&table(id), "h", None, "test").unwrap();
    }
    for round in 0..5 {
        let name = format!("p{round}");
        let barrier = Arc::new(Barrier::new(8));
        let threads: Vec<_> = (0..8)
            .map(|i| {
                let (store, barrier, name) = (Arc::clone(&stores[i % 2]), Arc::clone(&barrier), name.clone());
                std::thread::spawn(move || {
                    let target = ["a", "b", "c", "d"][i % 4];
                    barrier.wait();
                    let (_, at) = store.put_profile(&name, target, "test").unwrap().unwrap();
                    (time_of(&at), target)
                })
            })
            .collect();
        let results: Vec<_> = threads.into_iter().map(|t| t.join().unwrap()).collect();
        let latest = results.iter().map(|(at, _)| *at).max().unwrap();
        let kept = stores[1].profile(&name).unwrap().unwrap();
        assert!(
            results.iter().any(|(at, target)| *at == latest && *target == kept),
            "round {round}: kept {kept}, but the latest update ({latest}) was {results:?}"
        );
    }
}

fn key_ids_are_the_distinct_signers(open: Open) {
    let store = open();
    assert_eq!(store.key_ids().unwrap(), Vec::<String>::new());
    for (id, kid) in [("a", "k2"), ("b", "k1"), ("c", "k2")] {
        let mut t = table(id);
        t.key_id = kid.into();
        store.insert_table(&t, "h", None, "test").unwrap();
    }
    assert_eq!(store.key_ids().unwrap(), ["k1", "k2"]);
}

fn infeasible_answers_are_remembered_per_version(open: Open) {
    let store = open();
    assert_eq!(store.infeasible("h", "1.0.0").unwrap(), None);
    store.remember_infeasible("h", "1.0.0", "{\"failed\":[]}").unwrap();
    store.remember_infeasible("h", "1.0.0", "{\"other\":true}").unwrap();
    assert_eq!(
        store.infeasible("h", "1.0.0").unwrap().as_deref(),
        Some("{\"failed\":[]}"),
        "the first is kept"
    );
    assert_eq!(
        store.infeasible("h", "1.1.0").unwrap(),
        None,
        "another version's solver may answer otherwise"
    );
    assert_eq!(
        open().infeasible("h", "1.0.0").unwrap().as_deref(),
        Some("{\"failed\":[]}"),
        "another handle sees it"
    );
}

fn a_sound_store_is_ready(open: Open) {
    let store = open();
    store.readiness().unwrap();
    store.check_writable().unwrap();
}

/// Replicas starting together on an empty database: the schema is made once (PostgreSQL takes
/// an advisory lock around the migration), and every one of them works.
fn stores_opened_at_once_on_a_new_database_all_work(open: Open) {
    let open = Arc::new(open);
    let barrier = Arc::new(Barrier::new(4));
    let threads: Vec<_> = (0..4)
        .map(|i| {
            let (open, barrier) = (Arc::clone(&open), Arc::clone(&barrier));
            std::thread::spawn(move || {
                barrier.wait();
                let store = open();
                store.insert_table(&table(&format!("t{i}")), "h", None, "test").unwrap();
                store
            })
        })
        .collect();
    let stores: Vec<_> = threads.into_iter().map(|t| t.join().unwrap()).collect();
    for store in &stores {
        assert_eq!(store.list(None, 10).unwrap().len(), 4);
    }
}

/// `(actor, action, table, profile, previous)`: what one event says happened.
type Line<'a> = (&'a str, AuditAction, &'a str, Option<&'a str>, Option<&'a str>);

/// The [`Line`] of each event.
fn story(events: &[AuditEvent]) -> Vec<Line<'_>> {
    events
        .iter()
        .map(|e| {
            let (profile, previous) = (e.profile.as_deref(), e.previous_table_id.as_deref());
            (e.actor.as_str(), e.action, e.table_id.as_str(), profile, previous)
        })
        .collect()
}

fn the_trail_names_who_created_each_table_and_set_each_profile(open: Open) {
    let store = open();
    assert_eq!(store.audit(None, 100).unwrap(), [], "a new store has an empty trail");
    store.insert_table(&table("a"), "h", None, "alice").unwrap();
    store.insert_table(&table("b"), "h", None, "ci-bot").unwrap();
    assert_eq!(store.insert_table(&table("a"), "h", None, "mallory").unwrap(), Written::Existed);
    let (_, first) = store.put_profile("fleet", "a", "alice").unwrap().unwrap();
    let (_, second) = store.put_profile("fleet", "b", "ci-bot").unwrap().unwrap();
    let (_, third) = store.put_profile("fleet", "b", "alice").unwrap().unwrap();
    assert_eq!(store.put_profile("fleet", "missing", "mallory").unwrap(), None);
    let events = store.audit(None, 100).unwrap();
    use AuditAction::{ProfileSet as Set, TableCreated as Created};
    assert_eq!(
        story(&events),
        [
            ("alice", Created, "a", None, None),
            ("ci-bot", Created, "b", None, None),
            ("alice", Set, "a", Some("fleet"), None),
            ("ci-bot", Set, "b", Some("fleet"), Some("a")),
            ("alice", Set, "b", Some("fleet"), Some("b")),
        ],
        "an existing id and an unknown table append nothing; setting the same table is recorded"
    );
    let sets: Vec<&str> = events[2..].iter().map(|e| e.at.as_str()).collect();
    assert_eq!(sets, [first.as_str(), second.as_str(), third.as_str()], "at is the returned updated_at");
    assert_eq!(time_of(&events[0].at).offset(), time::UtcOffset::UTC);
    assert!(events.windows(2).all(|w| w[0].seq < w[1].seq), "{events:?}");
    assert_eq!(open().audit(None, 100).unwrap(), events, "durable, and another handle reads it");
}

fn a_profile_history_pages_in_order_with_its_previous_tables(open: Open) {
    let store = open();
    for id in ["a", "b", "c"] {
        store.insert_table(&table(id), "h", None, "alice").unwrap();
    }
    let moves = ["a", "b", "c", "a", "c"];
    for (i, id) in moves.iter().enumerate() {
        store.put_profile("fleet", id, &format!("actor{i}")).unwrap().unwrap();
        store.put_profile("other", id, "ci-bot").unwrap().unwrap();
    }
    let history = store.profile_history("fleet", None, 100).unwrap();
    let tables: Vec<&str> = history.iter().map(|e| e.table_id.as_str()).collect();
    assert_eq!(tables, moves);
    let previous: Vec<Option<&str>> = history.iter().map(|e| e.previous_table_id.as_deref()).collect();
    assert_eq!(previous, [None, Some("a"), Some("b"), Some("c"), Some("a")]);
    assert!(history
        .iter()
        .all(|e| e.profile.as_deref() == Some("fleet") && e.action == AuditAction::ProfileSet));
    let actors: Vec<&str> = history.iter().map(|e| e.actor.as_str()).collect();
    assert_eq!(actors, ["actor0", "actor1", "actor2", "actor3", "actor4"], "not the other profile's ci-bot");
    let mut paged = Vec::new();
    let mut after = None;
    loop {
        let page = store.profile_history("fleet", after, 2).unwrap();
        assert!(page.len() <= 2);
        let Some(last) = page.last() else { break };
        after = Some(last.seq);
        paged.extend(page);
    }
    assert_eq!(paged, history, "pages of two give the same sequence");
    assert_eq!(store.profile_history("nobody", None, 100).unwrap(), []);
    let all = store.audit(None, 100).unwrap();
    assert_eq!(store.audit(Some(all[4].seq), 3).unwrap(), all[5..8], "the whole trail pages too");
}

/// Six threads on two handles move one profile between tables: the history is one unbroken
/// chain (each event's previous table is the one the event before it set), in `seq` order. It
/// breaks if `seq` and commit order disagree for one profile (the profile's own write lock
/// already orders these; across profiles only the audit lock does, which the next test checks).
fn concurrent_moves_of_one_profile_keep_an_unbroken_history(open: Open) {
    let stores: Vec<Arc<dyn Store>> = vec![Arc::from(open()), Arc::from(open())];
    for id in ["a", "b", "c", "d"] {
        stores[0].insert_table(&table(id), "h", None, "alice").unwrap();
    }
    let barrier = Arc::new(Barrier::new(6));
    let threads: Vec<_> = (0..6)
        .map(|i| {
            let (store, barrier) = (Arc::clone(&stores[i % 2]), Arc::clone(&barrier));
            std::thread::spawn(move || {
                barrier.wait();
                for round in 0..10 {
                    let target = ["a", "b", "c", "d"][(i + round) % 4];
                    store.put_profile("fleet", target, &format!("writer{i}")).unwrap().unwrap();
                }
            })
        })
        .collect();
    threads.into_iter().for_each(|t| t.join().unwrap());
    let history = stores[1].profile_history("fleet", None, 1000).unwrap();
    assert_eq!(history.len(), 60);
    assert_eq!(history[0].previous_table_id, None, "the first set made the profile");
    for pair in history.windows(2) {
        assert!(pair[0].seq < pair[1].seq, "{pair:?}");
        assert_eq!(pair[1].previous_table_id.as_deref(), Some(pair[0].table_id.as_str()), "{pair:?}");
        assert!(time_of(&pair[0].at) <= time_of(&pair[1].at), "{pair:?}");
    }
    for i in 0..6 {
        let by = history.iter().filter(|e| e.actor == format!("writer{i}")).count();
        assert_eq!(by, 10, "writer{i}");
    }
    let kept = stores[0].profile("fleet").unwrap().unwrap();
    assert_eq!(history.last().unwrap().table_id, kept, "the last event is what the profile holds");
}

/// Writers on several profiles and tables commit while a reader follows the trail with `after`
/// = the last `seq` it saw: it must see every event. If a `seq` could commit after a larger one
/// (seq drawn out of commit order), the reader would skip it: without PostgreSQL's audit lock
/// this failed 3 runs out of 3 on a 2-core machine.
fn a_reader_following_the_trail_misses_no_concurrent_commit(open: Open) {
    let stores: Vec<Arc<dyn Store>> = vec![Arc::from(open()), Arc::from(open()), Arc::from(open())];
    stores[0].insert_table(&table("a"), "h", None, "alice").unwrap();
    let done = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let reader = {
        let (store, done) = (Arc::clone(&stores[2]), Arc::clone(&done));
        std::thread::spawn(move || {
            let (mut seen, mut after) = (Vec::new(), None);
            loop {
                let finished = done.load(Ordering::SeqCst);
                let page = store.audit(after, 1000).unwrap();
                after = page.last().map(|e| e.seq).or(after);
                seen.extend(page.into_iter().map(|e| e.seq));
                if finished {
                    return seen;
                }
            }
        })
    };
    let writers: Vec<_> = (0..4)
        .map(|i| {
            let store = Arc::clone(&stores[i % 2]);
            std::thread::spawn(move || {
                for round in 0..15 {
                    if round % 3 == 0 {
                        store.insert_table(&table(&format!("t{i}-{round}")), "h", None, "ci-bot").unwrap();
                    } else {
                        store.put_profile(&format!("p{i}"), "a", &format!("writer{i}")).unwrap().unwrap();
                    }
                }
            })
        })
        .collect();
    writers.into_iter().for_each(|t| t.join().unwrap());
    done.store(true, Ordering::SeqCst);
    let seen = reader.join().unwrap();
    let all: Vec<i64> = stores[0].audit(None, 1000).unwrap().iter().map(|e| e.seq).collect();
    assert_eq!(all.len(), 61);
    assert_eq!(seen, all, "the follower saw every event, once, in order");
}

/// UPDATE, DELETE (and TRUNCATE where there is one) past the store are refused by the database,
/// and the trail is unchanged.
fn the_audit_trail_is_append_only(open: Open, raw: Raw) {
    let store = open();
    store.insert_table(&table("a"), "h", None, "alice").unwrap();
    store.put_profile("fleet", "a", "alice").unwrap().unwrap();
    let before = store.audit(None, 100).unwrap();
    for sql in [
        "UPDATE audit_events SET actor = 'mallory'",
        "DELETE FROM audit_events",
        "DELETE FROM audit_events WHERE action = 'profile.set'",
    ] {
        let refused = raw(sql).expect_err(sql);
        assert!(refused.contains("append-only"), "{sql}: {refused}");
    }
    // SQLite has no TRUNCATE; PostgreSQL's is refused by a statement-level trigger.
    if let Err(refused) = raw("TRUNCATE audit_events") {
        assert!(refused.contains("append-only") || refused.contains("syntax error"), "{refused}");
    }
    assert_eq!(store.audit(None, 100).unwrap(), before, "nothing changed");
}

/// PostgreSQL at schema version 1 (made by rolling a new database back: the audit step undone)
/// holding tables and a profile: migration 2 backfills them by `(unrecorded)`, tables by
/// `created_at` then id, then the profiles.
#[test]
fn postgres_migration_backfills_what_existed_unrecorded() {
    let Some((open, raw)) = postgres_raw() else { return };
    drop(open());
    raw("DROP TABLE audit_events; DROP FUNCTION audit_events_append_only();
         DELETE FROM schema_migrations WHERE version = 2;
         INSERT INTO gain_tables (id, specification_hash, table_json, jws, key_id, created_at) VALUES
             ('b', 'h', '{}', 'a.b.c', 'k', '2026-01-02T00:00:00Z'),
             ('c', 'h', '{}', 'a.b.c', 'k', '2026-01-01T00:00:00Z'),
             ('a', 'h', '{}', 'a.b.c', 'k', '2026-01-02T00:00:00Z');
         INSERT INTO profiles VALUES ('fleet', 'b', '2026-01-03T00:00:00Z');")
    .unwrap();
    let store = open();
    let events = store.audit(None, 10).unwrap();
    use AuditAction::{ProfileSet as Set, TableCreated as Created};
    let unrecorded = "(unrecorded)";
    assert_eq!(
        story(&events),
        [
            (unrecorded, Created, "c", None, None),
            (unrecorded, Created, "a", None, None),
            (unrecorded, Created, "b", None, None),
            (unrecorded, Set, "b", Some("fleet"), None),
        ]
    );
    let at: Vec<&str> = events.iter().map(|e| e.at.as_str()).collect();
    assert_eq!(
        at,
        ["2026-01-01T00:00:00Z", "2026-01-02T00:00:00Z", "2026-01-02T00:00:00Z", "2026-01-03T00:00:00Z"]
    );
    drop(store);
    assert_eq!(open().audit(None, 10).unwrap(), events, "backfilled once");
}

/// A JWS whose payload is the row's table JSON is kept without it (RFC 7515, appendix F: the
/// row holds the JSON already) and read back whole; any other JWS is kept as it is.
fn a_jws_of_its_table_is_kept_detached_and_comes_back_whole(open: Open, raw: Raw) {
    use base64::Engine;
    let store = open();
    let mut signed = table("s");
    let payload = base64::engine::general_purpose::URL_SAFE_NO_PAD.encode(&signed.table_json);
    signed.jws = format!("eyJhbGciOiJFZERTQSJ9.{payload}.c2lnbmF0dXJl");
    store.insert_table(&signed, "h", None, "test").unwrap();
    store.insert_table(&table("o"), "h", None, "test").unwrap();
    assert_eq!(store.table("s").unwrap().unwrap().jws, signed.jws, "whole again");
    assert_eq!(store.table("o").unwrap().unwrap().jws, "a.b.c", "another payload as it was");
    // The column itself: the CHECK fails (an error) unless the stored JWS has no payload.
    raw("CREATE TABLE probe (detached BOOLEAN CHECK (detached))").unwrap();
    raw(
        "INSERT INTO probe SELECT jws = 'eyJhbGciOiJFZERTQSJ9..c2lnbmF0dXJl' FROM gain_tables WHERE id = 's'",
    )
    .unwrap();
    let whole = raw("INSERT INTO probe SELECT jws = 'a..c' FROM gain_tables WHERE id = 'o'");
    assert!(whole.is_err(), "the other JWS is kept whole");
}
