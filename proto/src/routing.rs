//! Which cloud replica answers a grounding query.
//!
//! zenoh sends a query of the default target to one complete queryable, and
//! always the same one, so several replicas behind one router would not
//! share the load. Each replica therefore also answers on its own addressed
//! key ([`crate::keys::grounding_at_replica`]) and the client picks the
//! replica with [`owner`] over the replicas it sees alive (their liveliness
//! tokens). A query goes to exactly one replica; when a replica leaves, only
//! the queries it would have owned move.

use crate::keys::KeyId;

/// Rendezvous (highest-random-weight) hashing: which of `replicas` owns the
/// query `request_id` of `uav`. The order of `replicas` does not matter, and
/// adding or removing a replica moves only the queries it owns.
pub fn owner<'a>(
    replicas: impl IntoIterator<Item = &'a KeyId>,
    uav: &KeyId,
    request_id: u64,
) -> Option<&'a KeyId> {
    replicas
        .into_iter()
        .max_by_key(|replica| (weight(replica.as_str(), uav.as_str(), request_id), *replica))
}

/// FNV-1a over the three ids, then the splitmix64 finaliser so that close
/// request ids spread.
fn weight(replica: &str, uav: &str, request_id: u64) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let bytes = replica
        .bytes()
        .chain([0xFF])
        .chain(uav.bytes())
        .chain([0xFF])
        .chain(request_id.to_le_bytes());
    for b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h ^= h >> 30;
    h = h.wrapping_mul(0xbf58_476d_1ce4_e5b9);
    h ^= h >> 27;
    h = h.wrapping_mul(0x94d0_49bb_1331_11eb);
    h ^ (h >> 31)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn ids(names: &[&str]) -> Vec<KeyId> {
        names.iter().map(|n| KeyId::new(*n).unwrap()).collect()
    }

    #[test]
    fn the_owner_does_not_depend_on_order_and_the_load_spreads() {
        let ab = ids(&["cloud-a", "cloud-b"]);
        let ba = ids(&["cloud-b", "cloud-a"]);
        let uav = KeyId::new("uav-1").unwrap();
        let mut a = 0;
        for id in 0..1000 {
            let o = owner(&ab, &uav, id).unwrap();
            assert_eq!(owner(&ba, &uav, id), Some(o));
            a += usize::from(o.as_str() == "cloud-a");
        }
        assert!((400..=600).contains(&a), "cloud-a owns {a} of 1000");
        assert_eq!(owner(&[], &uav, 1), None);
    }

    #[test]
    fn a_change_of_membership_moves_only_the_queries_it_must() {
        let two = ids(&["cloud-a", "cloud-b"]);
        let three = ids(&["cloud-a", "cloud-b", "cloud-c"]);
        let uav = KeyId::new("uav-2").unwrap();
        let mut moved = 0;
        for id in 0..1000 {
            let before = owner(&two, &uav, id).unwrap();
            let after = owner(&three, &uav, id).unwrap();
            assert!(after == before || after.as_str() == "cloud-c");
            moved += usize::from(after != before);
            // Losing cloud-c gives each of its queries back to its old owner.
            assert_eq!(owner(&two, &uav, id), Some(before));
        }
        assert!(
            (200..=460).contains(&moved),
            "{moved} of 1000 moved to cloud-c"
        );
    }
}
