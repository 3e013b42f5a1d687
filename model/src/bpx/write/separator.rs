//! The `Separator` section.

use super::{at, Writer};
use crate::params::ParamError;
use serde_json::{Map, Value};

impl Writer<'_> {
    /// The `Separator` section.
    pub(super) fn separator(&self) -> Result<Map<String, Value>, ParamError> {
        let p = self.set;
        let mut separator = Map::new();
        let v = self.number(
            &at("Separator", "Thickness [m]"),
            |a, b| a.separator.thickness_m == b.separator.thickness_m,
            p.separator.thickness_m,
            "separator.thickness_m",
        )?;
        separator.insert("Thickness [m]".into(), v);
        let (porosity, efficiency) = self.pores("Separator", "separator", 1, |s| {
            s.separator.electrolyte_fraction
        })?;
        separator.insert("Porosity".into(), porosity);
        separator.insert("Transport efficiency".into(), efficiency);
        Ok(separator)
    }
}
