//! The README stands alone: every file it names is in the repository, and it links nowhere
//! outside it (the method's corrections are in docs/method.md, not in a notes file elsewhere).

use std::path::Path;

/// The repository's top-level folders that documents point into.
const SOURCE_FOLDERS: [&str; 9] =
    ["core", "src", "tests", "docs", "fixtures", "scripts", "examples", "openapi", "benches"];

fn repository() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The paths a document names: markdown link targets and backticked repository paths such as
/// `core/src/pipeline.rs` or `tests/api/` (words with a slash and no space or shell syntax).
fn named_paths(text: &str) -> Vec<String> {
    let links = text.split("](").skip(1).filter_map(|rest| rest.split(')').next());
    let quoted = text.split('`').skip(1).step_by(2);
    links
        .chain(quoted)
        .filter(|p| p.contains('/') && !p.contains([' ', '$', '<', '{', '*', '=', '@', '|']))
        .filter(|p| !p.starts_with('/') && !p.contains("://") && !p.contains(':'))
        .map(|p| p.trim_end_matches('.').to_string())
        .collect()
}

#[test]
fn every_path_the_docs_name_exists_and_none_leaves_the_repository() {
    for doc in ["README.md", "docs/method.md"] {
        let text = std::fs::read_to_string(repository().join(doc)).unwrap();
        assert!(!text.contains("../"), "{doc} points outside the repository");
        let paths = named_paths(&text);
        assert!(paths.len() > 10, "{doc}: too few paths found ({paths:?}): is the parser broken?");
        let base = repository().join(doc).parent().unwrap().to_path_buf();
        let mut checked = 0;
        for path in paths {
            // Only paths into the repository's own folders: `data/api-token` or
            // `keys/key-NNNN.pem` name what a running service writes, not files of the repository.
            let top = path.split('/').next().unwrap();
            if !SOURCE_FOLDERS.contains(&top) && !base.join(top).exists() {
                continue;
            }
            let candidates = [repository().join(&path), base.join(&path)];
            assert!(candidates.iter().any(|c| c.exists()), "{doc} names {path}, which does not exist");
            checked += 1;
        }
        assert!(checked > 5, "{doc}: only {checked} repository paths checked");
    }
}

#[test]
fn the_path_parser_finds_links_and_quoted_paths() {
    let found = named_paths("see [the method](docs/method.md), `core/src/lib.rs` and `curl -s x/y`");
    assert_eq!(found, ["docs/method.md", "core/src/lib.rs"]);
}
