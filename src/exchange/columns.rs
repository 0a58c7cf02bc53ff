//! The column mapping of a recording: which header gives each sample field, in what unit
//! and times what scale, e.g. `t=t_s,u=qm_m,f=vir_V*35.15` or `u=X_mm[mm]`.
//!
//! An entry is `field=header`, then optionally `[unit]` (converted to SI) and `*scale`
//! (a plain factor, for what no unit says: volts to newtons). A header in quotes is taken
//! as written, brackets included (`u="GVL.aPos[1]"[mm]`). Fields left out keep their
//! own names (`t`, `u`, `f`, `ddy`, `y`) in SI units. Headers match case-insensitively.

use std::fmt;
use std::str::FromStr;

/// One field of a [`Sample`](crate::Sample).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Field {
    /// Time [s].
    T,
    /// Slide position [m].
    U,
    /// Motor force [N].
    F,
    /// TCP acceleration [m/s²].
    Ddy,
    /// TCP position [m].
    Y,
}

impl Field {
    /// Every field, in the exchange format's order.
    pub const ALL: [Field; 5] = [Field::T, Field::U, Field::F, Field::Ddy, Field::Y];

    /// The field's name (and its default header).
    pub fn name(self) -> &'static str {
        match self {
            Field::T => "t",
            Field::U => "u",
            Field::F => "f",
            Field::Ddy => "ddy",
            Field::Y => "y",
        }
    }

    /// The field's place in [`Field::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }

    /// Whether every record must have it (`t`, `u`, `f`).
    pub fn required(self) -> bool {
        matches!(self, Field::T | Field::U | Field::F)
    }

    /// The field of a name, in any case.
    pub fn from_name(name: &str) -> Option<Field> {
        Field::ALL
            .into_iter()
            .find(|f| f.name().eq_ignore_ascii_case(name.trim()))
    }

    /// The units it may be given in: (symbol, factor to SI); the first is SI.
    pub fn units(self) -> &'static [(&'static str, f64)] {
        const TIME: &[(&str, f64)] = &[("s", 1.0), ("ms", 1e-3), ("us", 1e-6), ("µs", 1e-6)];
        const LENGTH: &[(&str, f64)] = &[
            ("m", 1.0),
            ("mm", 1e-3),
            ("um", 1e-6),
            ("µm", 1e-6),
            ("nm", 1e-9),
        ];
        const FORCE: &[(&str, f64)] = &[("N", 1.0), ("kN", 1e3)];
        const ACCELERATION: &[(&str, f64)] = &[
            ("m/s^2", 1.0),
            ("m/s²", 1.0),
            ("m/s2", 1.0),
            ("mm/s^2", 1e-3),
            ("mm/s²", 1e-3),
            ("mm/s2", 1e-3),
        ];
        match self {
            Field::T => TIME,
            Field::U | Field::Y => LENGTH,
            Field::F => FORCE,
            Field::Ddy => ACCELERATION,
        }
    }

    /// The unit of this field written `symbol` (the Greek mu stands for the micro sign).
    pub fn unit(self, symbol: &str) -> Option<Unit> {
        let symbol = symbol.trim().replace('\u{3bc}', "\u{b5}");
        self.units()
            .iter()
            .find(|(s, _)| *s == symbol)
            .map(|&(symbol, factor)| Unit { symbol, factor })
    }

    fn quantity(self) -> &'static str {
        match self {
            Field::T => "time",
            Field::U | Field::Y => "length",
            Field::F => "force",
            Field::Ddy => "acceleration",
        }
    }

    /// The accepted unit symbols, for messages: `s, ms, us, µs`.
    pub fn unit_list(self) -> String {
        let names: Vec<&str> = self.units().iter().map(|(s, _)| *s).collect();
        names.join(", ")
    }
}

impl fmt::Display for Field {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A unit and its factor to SI.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Unit {
    /// As written (`mm`).
    pub symbol: &'static str,
    /// SI value of one of it (`1e-3`).
    pub factor: f64,
}

/// Where one field is read from.
#[derive(Debug, Clone, PartialEq)]
pub struct Column {
    /// The header to look for (matched case-insensitively).
    pub header: String,
    /// The unit the mapping gives, if any.
    pub unit: Option<Unit>,
    /// The factor the mapping gives (`*35.15`), if any.
    pub scale: Option<f64>,
}

impl Column {
    fn default_for(field: Field) -> Self {
        Self {
            header: field.name().to_string(),
            unit: None,
            scale: None,
        }
    }
}

/// Why a column mapping was refused; each names the entry.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum ColumnMapError {
    /// Nothing was given.
    #[error("the column mapping is empty (e.g. t=t_s,u=qm_m,f=vir_V*35.15)")]
    Empty,
    /// An entry is not `field=header`.
    #[error("'{entry}': expected field=header[unit]*scale, e.g. u=X_mm[mm]")]
    NotAnEntry {
        /// The entry.
        entry: String,
    },
    /// The field is not one of `t,u,f,ddy,y`.
    #[error("'{entry}': unknown field '{field}' (fields: t, u, f, ddy, y)")]
    UnknownField {
        /// The entry.
        entry: String,
        /// What was given as the field.
        field: String,
    },
    /// A field is mapped twice.
    #[error("field '{field}' is mapped twice")]
    DuplicateField {
        /// The field.
        field: &'static str,
    },
    /// The header is empty.
    #[error("'{entry}': the header is empty")]
    EmptyHeader {
        /// The entry.
        entry: String,
    },
    /// The scale is not a finite, non-zero number.
    #[error("'{entry}': scale '{scale}' is not a finite, non-zero number")]
    BadScale {
        /// The entry.
        entry: String,
        /// What was given.
        scale: String,
    },
    /// The unit is not one of the field's.
    #[error("'{entry}': '{unit}' is not a unit of {quantity} (use {known})")]
    UnknownUnit {
        /// The entry.
        entry: String,
        /// What was given.
        unit: String,
        /// What the field measures.
        quantity: &'static str,
        /// The units accepted.
        known: String,
    },
}

/// Which header gives each sample field: parsed once from `t=t_s,u=qm_m,f=vir_V*35.15`.
#[derive(Debug, Clone, PartialEq)]
pub struct ColumnMap {
    columns: [Column; 5],
    mapped: [bool; 5],
}

impl Default for ColumnMap {
    /// Every field under its own name, in SI units.
    fn default() -> Self {
        Self {
            columns: Field::ALL.map(Column::default_for),
            mapped: [false; 5],
        }
    }
}

impl ColumnMap {
    /// Where `field` is read from.
    pub fn column(&self, field: Field) -> &Column {
        &self.columns[field.index()]
    }

    /// Whether the mapping names `field` (a recording must then have its column, even an
    /// optional one's).
    pub fn is_mapped(&self, field: Field) -> bool {
        self.mapped[field.index()]
    }
}

impl FromStr for ColumnMap {
    type Err = ColumnMapError;

    fn from_str(spec: &str) -> Result<Self, ColumnMapError> {
        if spec.trim().is_empty() {
            return Err(ColumnMapError::Empty);
        }
        let mut map = ColumnMap::default();
        for entry in spec.split(',').map(str::trim).filter(|e| !e.is_empty()) {
            let (field, rest) = parse_entry(entry)?;
            if std::mem::replace(&mut map.mapped[field.index()], true) {
                return Err(ColumnMapError::DuplicateField {
                    field: field.name(),
                });
            }
            map.columns[field.index()] = rest;
        }
        Ok(map)
    }
}

fn parse_entry(entry: &str) -> Result<(Field, Column), ColumnMapError> {
    let owned = || entry.to_string();
    let (field, rest) = entry
        .split_once('=')
        .ok_or_else(|| ColumnMapError::NotAnEntry { entry: owned() })?;
    let field = Field::from_name(field).ok_or_else(|| ColumnMapError::UnknownField {
        entry: owned(),
        field: field.trim().to_string(),
    })?;
    let (rest, scale) = match rest.rsplit_once('*') {
        Some((rest, scale)) => match scale.trim().parse::<f64>() {
            Ok(s) if s.is_finite() && s != 0.0 => (rest, Some(s)),
            _ => {
                return Err(ColumnMapError::BadScale {
                    entry: owned(),
                    scale: scale.trim().to_string(),
                });
            }
        },
        None => (rest, None),
    };
    // A quoted header is taken as written (`u="GVL.aPos[1]"[mm]`); otherwise a trailing
    // bracket is the unit.
    let (header, symbol) = match rest.trim().strip_prefix('"') {
        Some(quoted) => {
            let (header, after) = quoted
                .split_once('"')
                .ok_or_else(|| ColumnMapError::NotAnEntry { entry: owned() })?;
            let symbol = match after.trim() {
                "" => None,
                a => Some(
                    a.strip_prefix('[')
                        .and_then(|a| a.strip_suffix(']'))
                        .ok_or_else(|| ColumnMapError::NotAnEntry { entry: owned() })?,
                ),
            };
            (header, symbol)
        }
        None => match split_unit(rest) {
            Some((header, symbol)) => (header, Some(symbol)),
            None => (rest.trim(), None),
        },
    };
    let unit = match symbol {
        Some(symbol) => Some(
            field
                .unit(symbol)
                .ok_or_else(|| ColumnMapError::UnknownUnit {
                    entry: owned(),
                    unit: symbol.trim().to_string(),
                    quantity: field.quantity(),
                    known: field.unit_list(),
                })?,
        ),
        None => None,
    };
    if header.is_empty() {
        return Err(ColumnMapError::EmptyHeader { entry: owned() });
    }
    Ok((
        field,
        Column {
            header: header.to_string(),
            unit,
            scale,
        },
    ))
}

/// `name [unit]` as `(name, unit)`, both trimmed; `None` without a trailing bracket.
pub(super) fn split_unit(text: &str) -> Option<(&str, &str)> {
    let text = text.trim();
    let inner = text.strip_suffix(']')?;
    let open = inner.rfind('[')?;
    Some((inner[..open].trim(), inner[open + 1..].trim()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn entries_with_units_and_scales() {
        let m: ColumnMap = "t=t_s, U = X_mm[mm], f=vir_V*35.15, ddy=acc [mm/s^2]*-1"
            .parse()
            .unwrap();
        assert_eq!(m.column(Field::T).header, "t_s");
        let u = m.column(Field::U);
        assert_eq!((u.header.as_str(), u.unit.unwrap().factor), ("X_mm", 1e-3));
        assert_eq!(m.column(Field::F).scale, Some(35.15));
        let a = m.column(Field::Ddy);
        assert_eq!((a.header.as_str(), a.scale), ("acc", Some(-1.0)));
        assert_eq!(a.unit.unwrap().symbol, "mm/s^2");
        // Unmapped: its own name, SI.
        assert_eq!(m.column(Field::Y), &Column::default_for(Field::Y));
        assert!(m.is_mapped(Field::Ddy) && !m.is_mapped(Field::Y));
        // Micro sign and Greek mu alike.
        for spec in ["u=p[µm]", "u=p[\u{3bc}m]", "u=p[um]"] {
            let m: ColumnMap = spec.parse().unwrap();
            assert_eq!(m.column(Field::U).unit.unwrap().factor, 1e-6, "{spec}");
        }
        // A quoted header is the header, brackets and all.
        let m: ColumnMap = "u=\"GVL.aPos[1]\"[mm],y=\"GVL.aPos[2]\"".parse().unwrap();
        assert_eq!(m.column(Field::U).header, "GVL.aPos[1]");
        assert_eq!(m.column(Field::U).unit.unwrap().symbol, "mm");
        assert_eq!(
            (m.column(Field::Y).header.as_str(), m.column(Field::Y).unit),
            ("GVL.aPos[2]", None)
        );
        let m: ColumnMap = "f=F[kN],t=time[ms]".parse().unwrap();
        assert_eq!(m.column(Field::F).unit.unwrap().factor, 1e3);
        assert_eq!(m.column(Field::T).unit.unwrap().factor, 1e-3);
    }

    #[test]
    fn bad_mappings_name_the_entry() {
        let err = |s: &str| s.parse::<ColumnMap>().unwrap_err().to_string();
        assert_eq!(
            err(""),
            "the column mapping is empty (e.g. t=t_s,u=qm_m,f=vir_V*35.15)"
        );
        assert_eq!(
            err("t=t_s,u"),
            "'u': expected field=header[unit]*scale, e.g. u=X_mm[mm]"
        );
        assert_eq!(
            err("x=t_s"),
            "'x=t_s': unknown field 'x' (fields: t, u, f, ddy, y)"
        );
        assert_eq!(err("u=a,u=b"), "field 'u' is mapped twice");
        assert_eq!(err("u=[mm]"), "'u=[mm]': the header is empty");
        assert_eq!(
            err("u=\"a[1]"),
            "'u=\"a[1]': expected field=header[unit]*scale, e.g. u=X_mm[mm]"
        );
        assert_eq!(
            err("f=v*0"),
            "'f=v*0': scale '0' is not a finite, non-zero number"
        );
        assert_eq!(
            err("f=v*x"),
            "'f=v*x': scale 'x' is not a finite, non-zero number"
        );
        assert_eq!(
            err("u=X[mN]"),
            "'u=X[mN]': 'mN' is not a unit of length (use m, mm, um, µm, nm)"
        );
        assert_eq!(
            err("f=X[mm]"),
            "'f=X[mm]': 'mm' is not a unit of force (use N, kN)"
        );
    }
}
