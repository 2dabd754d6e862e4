//! The plugin catalog: every plugin registers its kind, name, summary and config keys here
//! (with [`register_plugin!`](crate::register_plugin)), so the CLI can list them, error messages
//! can name them and tests can see which package registered what.

/// The kinds of plugin.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum PluginKind {
    /// A magnet's field model (a rig's `[magnets.model]`).
    FieldModel,
    /// A sensor driver (a rig's `[sensors.driver]`).
    Sensor,
    /// A least-squares solver (a rig's `[solver]`).
    Solver,
    /// A calibration stage (an entry of a rig's `calibration` list).
    Calibrator,
    /// A pose estimator (the tracker crate's `[estimator]` section): frame by frame or a
    /// Kalman filter.
    Estimator,
    /// A pose sink of the live pipeline (an entry of `[live] sinks`): a CSV file, standard output,
    /// OpenIGTLink.
    Sink,
}

impl PluginKind {
    /// The kind as `magtrack plugins` lists it and messages name it, kebab-case (`field-model`),
    /// as it serialises.
    pub fn name(self) -> &'static str {
        match self {
            PluginKind::FieldModel => "field-model",
            PluginKind::Sensor => "sensor",
            PluginKind::Solver => "solver",
            PluginKind::Calibrator => "calibrator",
            PluginKind::Estimator => "estimator",
            PluginKind::Sink => "sink",
        }
    }
}

/// One config key of a plugin.
#[derive(Debug, serde::Serialize)]
pub struct KeyInfo {
    /// The key as written in the plugin's table, e.g. `diameter`.
    pub name: &'static str,
    /// What it holds and in which unit, e.g. "flux density", "integer".
    pub kind: &'static str,
    /// The default, or "required".
    pub default: &'static str,
    /// What the key sets, in a few words, for `magtrack plugins`.
    pub doc: &'static str,
}

/// A catalog entry. `name` is the `type = "..."` users write, identical to the typetag name.
#[derive(Debug, serde::Serialize)]
pub struct PluginInfo {
    /// The Cargo package that registered it ([`register_plugin!`](crate::register_plugin) fills
    /// it in), so that a test can tell a linked plugin crate that registers nothing.
    pub package: &'static str,
    /// Which plugin trait it implements, and so where in a rig it goes.
    pub kind: PluginKind,
    /// The name users write as `type = "..."` in its table.
    pub name: &'static str,
    /// One line on what the plugin is, for `magtrack plugins`.
    pub summary: &'static str,
    /// Its config keys besides `type`.
    pub keys: &'static [KeyInfo],
    /// A typical config: the keys after `type`, as in a TOML inline table (`moment = "1 A m^2"`),
    /// or empty when none stands alone (a driver needs its device). `magtrack plugins` shows it,
    /// and the shared field-model and solver tests and benches build every registered plugin of
    /// those kinds from it.
    pub example: &'static str,
}

impl PluginInfo {
    /// The example as a whole inline table, `{ type = "name", ... }`.
    pub fn example_table(&self) -> String {
        if self.example.is_empty() {
            format!("{{ type = \"{}\" }}", self.name)
        } else {
            format!("{{ type = \"{}\", {} }}", self.name, self.example)
        }
    }
}

inventory::collect!(PluginInfo);

/// Registers a [`PluginInfo`] in the catalog, its `package` the calling crate's:
///
/// ```ignore
/// magtrack_core::register_plugin! {
///     kind: PluginKind::FieldModel,
///     name: "ring",
///     summary: "axially magnetised ring",
///     keys: &[],
///     example: "",
/// }
/// ```
#[macro_export]
macro_rules! register_plugin {
    ($($field:ident: $value:expr),+ $(,)?) => {
        $crate::inventory::submit! {
            $crate::catalog::PluginInfo {
                package: ::core::env!("CARGO_PKG_NAME"),
                $($field: $value),+
            }
        }
    };
}

/// The registered entries of one package (its Cargo name).
pub fn registered_by(package: &str) -> Vec<&'static PluginInfo> {
    plugins()
        .into_iter()
        .filter(|p| p.package == package)
        .collect()
}

/// Every registered plugin, sorted by kind then name.
pub fn plugins() -> Vec<&'static PluginInfo> {
    let mut all: Vec<_> = inventory::iter::<PluginInfo>.into_iter().collect();
    all.sort_by_key(|p| (p.kind, p.name));
    all
}

/// The registered names of one kind.
pub fn names(kind: PluginKind) -> Vec<&'static str> {
    plugins()
        .into_iter()
        .filter(|p| p.kind == kind)
        .map(|p| p.name)
        .collect()
}

/// The registered name closest to `wanted`, if any is reasonably close.
pub fn nearest(kind: PluginKind, wanted: &str) -> Option<&'static str> {
    nearest_name(names(kind), wanted)
}

/// The name among `names` closest to `wanted`, if any is close.
pub fn nearest_name<'a>(names: impl IntoIterator<Item = &'a str>, wanted: &str) -> Option<&'a str> {
    names
        .into_iter()
        .map(|name| (strsim::jaro_winkler(name, wanted), name))
        .filter(|(score, _)| *score > 0.7)
        .max_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, name)| name)
}
