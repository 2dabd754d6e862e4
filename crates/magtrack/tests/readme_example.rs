//! The README's complete rig example is `configs/seed-two-sensors.toml`, character for character.

use std::path::Path;

#[test]
fn the_readme_example_is_the_config_file() {
    let readme = magtrack_fixtures::readme::text();
    let intro = "A complete example, `configs/seed-two-sensors.toml` as it is";
    let at = readme
        .find(intro)
        .expect("the README introduces its example");
    let start = at + readme[at..].find("```toml\n").unwrap() + "```toml\n".len();
    let block = &readme[start..start + readme[start..].find("```").unwrap()];
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/seed-two-sensors.toml");
    let file = std::fs::read_to_string(&path).unwrap();
    assert_eq!(block, file, "the README's example and {}", path.display());
}
