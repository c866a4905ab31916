//! Geodetic <-> local NED about a chosen origin, for putting several aircraft into one frame.
//!
//! A real PX4 reports LOCAL_POSITION_NED about its own EKF origin, which differs per aircraft, so a
//! flock converts each aircraft's GLOBAL_POSITION_INT about one shared origin instead.
//!
//! The projection is the azimuthal equidistant projection on a sphere of radius 6 371 000 m, which is
//! the one PX4 itself uses for its local frame, so for an aircraft whose EKF origin is `origin` the
//! result agrees with its own LOCAL_POSITION_NED. Down is `-(alt - origin.alt)`: altitude, not the
//! distance below the origin's tangent plane (as in PX4).
//!
//! Error bounds, for points within `d` of the origin:
//! * Round trip `from_ned(to_ned(p))` is exact up to f64 rounding (well below 1 mm at 5 km).
//! * On the sphere, distance and bearing from the origin are exact; other distances are stretched by a
//!   relative error of at most about `(d/R)^2 / 6`, i.e. 1e-7 (0.5 mm) at d = 5 km.
//! * Against the true WGS-84 ellipsoid, the sphere makes the scale wrong by up to 0.6 % (north-south
//!   +0.56 % at the equator to -0.45 % at the poles, east-west -0.11 % to -0.45 %): up to 30 m at 5 km in
//!   absolute terms, but only 0.3 m on a 50 m spacing between two aircraft in the same frame.
//! * Ignoring Earth curvature in "down" differs from a tangent plane by `d^2 / 2R`, 2 m at 5 km.

/// Earth radius PX4 uses for its local projection, m.
pub const EARTH_RADIUS_M: f64 = 6_371_000.0;

/// Latitude and longitude in degrees (WGS-84), altitude in m above mean sea level.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct GeoPoint {
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub alt_m: f64,
}

impl GeoPoint {
    pub fn new(lat_deg: f64, lon_deg: f64, alt_m: f64) -> Self {
        GeoPoint { lat_deg, lon_deg, alt_m }
    }
}

/// `point` in NED metres about `origin`.
pub fn to_ned(origin: &GeoPoint, point: &GeoPoint) -> [f64; 3] {
    let (sin_lat0, cos_lat0) = origin.lat_deg.to_radians().sin_cos();
    let (sin_lat, cos_lat) = point.lat_deg.to_radians().sin_cos();
    let (sin_dlon, cos_dlon) = (point.lon_deg - origin.lon_deg).to_radians().sin_cos();

    // Direction to the point scaled by sin(c), c the central angle; atan2 keeps c accurate when small.
    let north = cos_lat0 * sin_lat - sin_lat0 * cos_lat * cos_dlon;
    let east = cos_lat * sin_dlon;
    let cos_c = sin_lat0 * sin_lat + cos_lat0 * cos_lat * cos_dlon;
    let sin_c = north.hypot(east);
    let c = sin_c.atan2(cos_c);
    let k = if sin_c > 1e-15 { c / sin_c } else { 1.0 };
    [k * north * EARTH_RADIUS_M, k * east * EARTH_RADIUS_M, origin.alt_m - point.alt_m]
}

/// The inverse of [`to_ned`].
pub fn from_ned(origin: &GeoPoint, ned: [f64; 3]) -> GeoPoint {
    let [n, e, d] = ned;
    let alt_m = origin.alt_m - d;
    let rho = n.hypot(e);
    if rho < 1e-9 {
        return GeoPoint { alt_m, ..*origin };
    }
    let c = rho / EARTH_RADIUS_M;
    let (sin_c, cos_c) = c.sin_cos();
    let (sin_lat0, cos_lat0) = origin.lat_deg.to_radians().sin_cos();
    let lat = (cos_c * sin_lat0 + n * sin_c * cos_lat0 / rho).clamp(-1.0, 1.0).asin();
    let dlon = (e * sin_c).atan2(rho * cos_lat0 * cos_c - n * sin_lat0 * sin_c);
    let lon_deg = wrap_deg(origin.lon_deg + dlon.to_degrees());
    GeoPoint { lat_deg: lat.to_degrees(), lon_deg, alt_m }
}

/// Longitude into [-180, 180).
fn wrap_deg(lon: f64) -> f64 {
    (lon + 180.0).rem_euclid(360.0) - 180.0
}

/// Parses "LAT,LON" (degrees) as a point at altitude 0 (a command-line origin).
pub fn parse_origin(s: &str) -> Result<GeoPoint, String> {
    let (lat, lon) = s.split_once(',').ok_or("expected LAT,LON in degrees")?;
    let lat: f64 = lat.trim().parse().map_err(|e| format!("latitude: {e}"))?;
    let lon: f64 = lon.trim().parse().map_err(|e| format!("longitude: {e}"))?;
    if !(lat.abs() <= 90.0 && lon.abs() <= 180.0) {
        return Err(format!("{lat},{lon} is not a latitude and longitude"));
    }
    Ok(GeoPoint::new(lat, lon, 0.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dist(a: &GeoPoint, b: &GeoPoint) -> f64 {
        // Metres between two points, through the projection about the first.
        let ned = to_ned(a, b);
        (ned[0] * ned[0] + ned[1] * ned[1] + ned[2] * ned[2]).sqrt()
    }

    #[test]
    fn one_arc_minute_north_is_one_nautical_mile_of_the_sphere() {
        let o = GeoPoint::new(47.0, 8.0, 500.0);
        let p = GeoPoint::new(47.0 + 1.0 / 60.0, 8.0, 520.0);
        let ned = to_ned(&o, &p);
        let expect = EARTH_RADIUS_M * (1.0f64 / 60.0).to_radians();
        assert!((ned[0] - expect).abs() < 1e-6, "{ned:?}");
        assert!(ned[1].abs() < 1e-9);
        assert!((ned[2] + 20.0).abs() < 1e-12, "down is minus the altitude gain");
    }

    #[test]
    fn east_at_the_equator_and_distance_is_great_circle() {
        let o = GeoPoint::new(0.0, 10.0, 0.0);
        let ned = to_ned(&o, &GeoPoint::new(0.0, 10.01, 0.0));
        assert!((ned[1] - EARTH_RADIUS_M * 0.01f64.to_radians()).abs() < 1e-6);
        // Haversine distance from the origin equals the projected range.
        let (o, p) = (GeoPoint::new(60.0, 5.0, 0.0), GeoPoint::new(60.03, 5.05, 0.0));
        let (lat1, lat2) = (o.lat_deg.to_radians(), p.lat_deg.to_radians());
        let dlat = lat2 - lat1;
        let dlon = (p.lon_deg - o.lon_deg).to_radians();
        let h = (dlat / 2.0).sin().powi(2) + lat1.cos() * lat2.cos() * (dlon / 2.0).sin().powi(2);
        let great_circle = 2.0 * EARTH_RADIUS_M * h.sqrt().asin();
        assert!((dist(&o, &p) - great_circle).abs() < 1e-6);
    }

    #[test]
    fn round_trip_within_1_cm_over_5_km() {
        for origin in [
            GeoPoint::new(47.397742, 8.545594, 488.0),
            GeoPoint::new(-33.9, 151.2, 20.0),
            GeoPoint::new(0.0, 179.99, 0.0), // across the date line
            GeoPoint::new(78.2, 15.6, 100.0),
        ] {
            for i in 0..64 {
                let bearing = i as f64 * std::f64::consts::TAU / 64.0;
                for range in [0.0, 1.0, 100.0, 1000.0, 5000.0] {
                    let ned = [range * bearing.cos(), range * bearing.sin(), -50.0 + i as f64];
                    let p = from_ned(&origin, ned);
                    let back = to_ned(&origin, &p);
                    let err =
                        ((back[0] - ned[0]).powi(2) + (back[1] - ned[1]).powi(2) + (back[2] - ned[2]).powi(2)).sqrt();
                    assert!(err < 0.01, "origin {origin:?} ned {ned:?} back {back:?}");
                    // And the other way round, through geodetic coordinates.
                    let again = from_ned(&origin, back);
                    assert!(dist(&p, &again) < 0.01);
                }
            }
        }
    }

    #[test]
    fn origins_parse_or_say_why() {
        let o = parse_origin("47.397742, 8.545594").unwrap();
        assert_eq!((o.lat_deg, o.lon_deg), (47.397742, 8.545594));
        for bad in ["47.4", "north,8", "47,east", "91,0", "0,181", "NaN,0"] {
            assert!(parse_origin(bad).is_err(), "{bad}");
        }
    }
}
