//! docs/config.md's complete rig example is `configs/seed-two-sensors.toml`, character for
//! character.

use std::path::Path;

#[test]
fn the_documented_example_is_the_config_file() {
    let page = magtrack_fixtures::readme::docs("config.md");
    let intro = "A complete example, `configs/seed-two-sensors.toml` as it is";
    let at = page
        .find(intro)
        .expect("docs/config.md introduces its example");
    let start = at + page[at..].find("```toml\n").unwrap() + "```toml\n".len();
    let block = &page[start..start + page[start..].find("```").unwrap()];
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/seed-two-sensors.toml");
    let file = std::fs::read_to_string(&path).unwrap();
    assert_eq!(
        block,
        file,
        "docs/config.md's example and {}",
        path.display()
    );
}
