//! Sections of the rig file that the core does not know: `[simulation]` (the sim crate), `[live]`
//! (the live crate), and whatever else a crate registers. The owning crate implements
//! [`RigSection`] for its schema and registers it with [`register_section!`](crate::register_section);
//! [`Rig::parse`](crate::Rig::parse) hands each registered top-level key to its parser (an absent
//! section gets its default), refuses a key nobody registered, and keeps the parsed sections for
//! the owner to read back with [`Rig::section`](crate::Rig::section).

use crate::error::{InputError, Invalid};
use crate::parse::parse_toml;
use crate::rig::Rig;
use serde::de::{DeserializeOwned, Deserializer, IgnoredAny, MapAccess, Visitor};
use serde::Deserialize;
use std::any::Any;
use std::fmt;
use std::marker::PhantomData;
use std::path::Path;

/// One top-level section of the rig file, owned by the crate that uses it.
pub trait RigSection: DeserializeOwned + Default + fmt::Debug + Send + Sync + 'static {
    /// Its top-level key (`simulation` for `[simulation]`).
    const KEY: &'static str;

    /// Keys that once were in this section and now live elsewhere: a rig still writing one is
    /// refused with a message saying where it went.
    const MOVED: &'static [MovedKey] = &[];

    /// Checks the section against the resolved rig; the key path of an error starts with
    /// [`KEY`](Self::KEY).
    fn check(&self, _rig: &Rig) -> Result<(), Invalid> {
        Ok(())
    }

    /// The section resolved, SI units, for `magtrack rig`.
    fn to_json(&self, rig: &Rig) -> serde_json::Value;
}

/// A key that moved: a rig writing `from` (a dotted path from the top of the file) is refused
/// with `to` as the place it went.
#[derive(Debug, Clone, Copy)]
pub struct MovedKey {
    /// The old dotted key path, from the top of the file (`tracking.gate.workspace_margin`).
    pub from: &'static str,
    /// Where it went, for the message (`tracking.gate.volume_margin`).
    pub to: &'static str,
}

/// A registered section as the rig keeps it, its type erased.
pub trait AnySection: fmt::Debug + Send + Sync {
    /// Its top-level key ([`RigSection::KEY`]).
    fn key(&self) -> &'static str;
    /// Checks it against the resolved rig ([`RigSection::check`]).
    fn check(&self, rig: &Rig) -> Result<(), Invalid>;
    /// The section resolved, SI units, for `magtrack rig` ([`RigSection::to_json`]).
    fn to_json(&self, rig: &Rig) -> serde_json::Value;
    /// Itself as [`Any`], to downcast to the section's own type.
    fn as_any(&self) -> &dyn Any;
    /// Itself as [`Any`], to downcast to the section's own type and change it.
    fn as_any_mut(&mut self) -> &mut dyn Any;
}

impl<S: RigSection> AnySection for S {
    fn key(&self) -> &'static str {
        S::KEY
    }
    fn check(&self, rig: &Rig) -> Result<(), Invalid> {
        RigSection::check(self, rig)
    }
    fn to_json(&self, rig: &Rig) -> serde_json::Value {
        RigSection::to_json(self, rig)
    }
    fn as_any(&self) -> &dyn Any {
        self
    }
    fn as_any_mut(&mut self) -> &mut dyn Any {
        self
    }
}

/// What the registry holds of a section: its key, its moved keys and its parser.
pub struct SectionInfo {
    /// The section's top-level key ([`RigSection::KEY`]).
    pub key: &'static str,
    /// The Cargo package that registered it (`register_section!` fills it in).
    pub package: &'static str,
    /// Its keys that moved elsewhere ([`RigSection::MOVED`]), refused with where they went.
    pub moved: &'static [MovedKey],
    /// Parses the section out of the whole rig text (its default when the text has none).
    pub parse: fn(&str, &Path) -> Result<Box<dyn AnySection>, InputError>,
}

impl SectionInfo {
    /// The entry of section `S`, registered by the Cargo package `package`.
    pub const fn of<S: RigSection>(package: &'static str) -> Self {
        SectionInfo {
            key: S::KEY,
            package,
            moved: S::MOVED,
            parse: parse_boxed::<S>,
        }
    }
}

inventory::collect!(SectionInfo);

/// Registers a [`RigSection`] type: `magtrack_core::register_section!(SimulationConfig);`.
#[macro_export]
macro_rules! register_section {
    ($section:ty) => {
        $crate::inventory::submit! {
            $crate::section::SectionInfo::of::<$section>(::core::env!("CARGO_PKG_NAME"))
        }
    };
}

/// The registered sections, sorted by key.
pub fn registered() -> Vec<&'static SectionInfo> {
    let mut sections: Vec<&SectionInfo> = inventory::iter::<SectionInfo>.into_iter().collect();
    sections.sort_by_key(|s| s.key);
    sections
}

fn parse_boxed<S: RigSection>(
    text: &str,
    source: &Path,
) -> Result<Box<dyn AnySection>, InputError> {
    let only: Only<S> = parse_toml(text, source)?;
    Ok(Box::new(only.0.unwrap_or_default()))
}

/// Deserialises the value under `S::KEY` of a whole document and skips every other key, so that
/// the document's key paths and line numbers reach the messages unchanged.
struct Only<S>(Option<S>);

impl<'de, S: RigSection> Deserialize<'de> for Only<S> {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct OnlyVisitor<S>(PhantomData<S>);
        impl<'de, S: RigSection> Visitor<'de> for OnlyVisitor<S> {
            type Value = Only<S>;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                write!(f, "a rig file with an optional [{}] section", S::KEY)
            }
            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Only<S>, A::Error> {
                let mut section = None;
                while let Some(key) = map.next_key::<String>()? {
                    if key == S::KEY {
                        section = Some(map.next_value::<S>()?);
                    } else {
                        map.next_value::<IgnoredAny>()?;
                    }
                }
                Ok(Only(section))
            }
        }
        deserializer.deserialize_map(OnlyVisitor(PhantomData))
    }
}

/// The sections of one rig, parsed, in key order.
#[derive(Debug, Default)]
pub struct Sections(Vec<Box<dyn AnySection>>);

impl Sections {
    pub(crate) fn new(sections: Vec<Box<dyn AnySection>>) -> Self {
        Sections(sections)
    }

    /// Every section, in key order.
    pub fn iter(&self) -> impl Iterator<Item = &dyn AnySection> {
        self.0.iter().map(|s| s.as_ref())
    }

    /// The section of type `S`; None when `S` is not registered.
    pub fn get<S: RigSection>(&self) -> Option<&S> {
        self.0.iter().find_map(|s| s.as_any().downcast_ref::<S>())
    }

    /// The section of type `S`, to change; None when `S` is not registered.
    pub fn get_mut<S: RigSection>(&mut self) -> Option<&mut S> {
        self.0
            .iter_mut()
            .find_map(|s| s.as_any_mut().downcast_mut::<S>())
    }
}

/// Whether `table` holds the dotted path `key`.
pub(crate) fn holds(table: &toml::Table, key: &str) -> bool {
    let mut parts = key.split('.');
    let Some(first) = parts.next() else {
        return false;
    };
    let mut value = match table.get(first) {
        Some(v) => v,
        None => return false,
    };
    for part in parts {
        match value.get(part) {
            Some(v) => value = v,
            None => return false,
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The core alone registers no section: a key no crate of the workspace registers is
    /// unknown; `[simulation]`, the sim crate's, is passed over (the parse goes on to what the
    /// core itself needs).
    #[test]
    fn a_section_no_crate_registers_is_an_unknown_key_and_an_unlinked_one_is_passed_over() {
        let error = Rig::parse(
            "name = \"x\"\n[simulashun]\ntrials = 1\n",
            Path::new("r.toml"),
        )
        .unwrap_err()
        .to_string();
        assert!(
            error.starts_with("r.toml: key `simulashun`: unknown top-level key")
                && error.contains("known keys: name, description, magnets"),
            "{error}"
        );
        let error = Rig::parse(
            "name = \"x\"\n[simulation]\ntrials = 1\n",
            Path::new("r.toml"),
        )
        .unwrap_err()
        .to_string();
        assert!(
            error.contains("magnets") && !error.contains("simulation"),
            "{error}"
        );
    }

    #[test]
    fn a_moved_core_key_says_where_it_went() {
        let text = "name = \"x\"\n[tracking.gate]\nworkspace_margin = \"2 cm\"\n";
        let error = Rig::parse(text, Path::new("r.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            error.contains(
                "`tracking.gate.workspace_margin` has moved to `tracking.gate.volume_margin`"
            ),
            "{error}"
        );
    }

    #[test]
    fn dotted_paths_are_found_in_a_table() {
        let table: toml::Table = toml::from_str("[a.b]\nc = 1\n").unwrap();
        assert!(holds(&table, "a") && holds(&table, "a.b.c"));
        assert!(!holds(&table, "a.c") && !holds(&table, "b"));
    }
}
