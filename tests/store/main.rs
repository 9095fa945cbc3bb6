//! The store test-suite: every test runs against both implementations of `Store`, the embedded
//! SQLite one and the PostgreSQL one (on a real server these tests start; see
//! `tests/common/postgres.rs`). Each test gets a database of its own.

#[path = "../common/postgres.rs"]
#[allow(dead_code)]
mod pg_server;

use pdc_gains::store::{PostgresStore, SqliteStore, Store, StoredTable, Summary, Svg, Written};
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

fn sqlite() -> (Open, tempfile::TempDir) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("db.sqlite");
    (Box::new(move || Box::new(SqliteStore::open(&path).unwrap()) as Box<dyn Store>), dir)
}

fn postgres() -> Option<Open> {
    static NEXT: AtomicUsize = AtomicUsize::new(0);
    let pg = server()?;
    let url = pg.create_database(&format!("suite_{}", NEXT.fetch_add(1, Ordering::SeqCst)));
    Some(Box::new(move || Box::new(PostgresStore::connect(&url).unwrap()) as Box<dyn Store>))
}

/// `#[test]`s for each backend from functions taking an [`Open`].
macro_rules! suite {
    ($($name:ident),* $(,)?) => {
        mod sqlite {
            $(#[test] fn $name() { let (open, _dir) = super::sqlite(); super::$name(open) })*
        }
        mod postgres {
            $(#[test] fn $name() { if let Some(open) = super::postgres() { super::$name(open) } })*
        }
    };
}

suite!(
    tables_are_immutable_and_paged,
    reports_come_back_whole,
    a_write_outlives_the_store_that_made_it,
    profiles_follow_and_need_a_table,
    concurrent_creates_of_one_id_store_one_row_and_all_read_it,
    concurrent_profile_updates_keep_the_last_commit,
    key_ids_are_the_distinct_signers,
    infeasible_answers_are_remembered_per_version,
    a_sound_store_is_ready,
    stores_opened_at_once_on_a_new_database_all_work,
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
    assert_eq!(store.insert_table(&table("b"), "hb", None).unwrap(), Written::Created);
    let mut other = table("b");
    other.table_json = "{\"x\":1}".into();
    other.jws = "d.e.f".into();
    assert_eq!(store.insert_table(&other, "hb", None).unwrap(), Written::Existed);
    assert_eq!(store.table("b").unwrap().unwrap(), table("b"), "the first write is kept whole");
    store.insert_table(&table("a"), "ha", None).unwrap();
    store.insert_table(&table("c"), "hc", None).unwrap();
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
    store.insert_table(&table("a"), "h", Some(&compressed)).unwrap();
    store.insert_table(&table("b"), "h", None).unwrap();
    let back = store.report("a").unwrap().unwrap().unwrap();
    assert_eq!(back, compressed);
    assert_eq!(back.plain().unwrap(), svg.as_bytes());
    assert_eq!(store.report("b").unwrap(), Some(None));
    assert_eq!(store.report("missing").unwrap(), None);
}

fn a_write_outlives_the_store_that_made_it(open: Open) {
    let store = open();
    store.insert_table(&table("a"), "h", None).unwrap();
    store.put_profile("p", "a").unwrap().unwrap();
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
    store.insert_table(&table("a"), "h", None).unwrap();
    store.insert_table(&table("b"), "h", None).unwrap();
    let (written, first) = store.put_profile("p", "a").unwrap().unwrap();
    assert_eq!(written, Written::Created);
    let (written, second) = store.put_profile("p", "b").unwrap().unwrap();
    assert_eq!(written, Written::Existed);
    assert!(time_of(&second) >= time_of(&first), "{second} before {first}");
    assert_eq!(time_of(&first).offset(), time::UtcOffset::UTC);
    assert_eq!(store.profile("p").unwrap().as_deref(), Some("b"));
    assert_eq!(store.put_profile("q", "missing").unwrap(), None);
    assert_eq!(store.profile("q").unwrap(), None);
    assert_eq!(store.put_profile("p", "missing").unwrap(), None);
    assert_eq!(store.profile("p").unwrap().as_deref(), Some("b"), "a refused update changes nothing");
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
                    let written = store.insert_table(&mine, "h", None).unwrap();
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
        stores[0].insert_table(&table(id), "h", None).unwrap();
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
                    let (_, at) = store.put_profile(&name, target).unwrap().unwrap();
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
        store.insert_table(&t, "h", None).unwrap();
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
                store.insert_table(&table(&format!("t{i}")), "h", None).unwrap();
                store
            })
        })
        .collect();
    let stores: Vec<_> = threads.into_iter().map(|t| t.join().unwrap()).collect();
    for store in &stores {
        assert_eq!(store.list(None, 10).unwrap().len(), 4);
    }
}
