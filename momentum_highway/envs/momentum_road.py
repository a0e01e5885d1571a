"""A highway-env ``Road`` without the all-pairs hot spots of ``neighbour_vehicles`` and ``step``.

Stock highway-env projects every vehicle onto the searched lane for every neighbour query
(O(n) ``local_coordinates`` calls per query, O(n^2) per frame) and tests every pair for
collision. Here lane membership is computed once per frame and collision pairs are
pre-filtered with one vectorised distance test that is exactly highway-env's own
"spherical pre-check", so collisions are unchanged.

Neighbour search differs in one modelling detail: a vehicle counts on a lane when that lane is
its current or its target lane (a vehicle changing lanes occupies both), instead of highway-env's
"within the lane's width plus 1 m" geometric test.
"""

from __future__ import annotations

import numpy as np
from highway_env.road.road import Road
from highway_env.vehicle.objects import Landmark


class MomentumRoad(Road):
    def __init__(self, *args, fast_neighbours: bool = True, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.fast_neighbours = fast_neighbours
        self._frame = 0
        self._cache_frame = -1
        self._members: dict = {}
        self._lane_index_of = {
            id(lane): (_from, _to, k)
            for _from, tos in self.network.graph.items()
            for _to, lanes in tos.items()
            for k, lane in enumerate(lanes)
        }

    def step(self, dt: float) -> None:
        for vehicle in self.vehicles:
            vehicle.step(dt)
        self._frame += 1
        n = len(self.vehicles)
        if n > 1:
            pos = np.array([v.position for v in self.vehicles])
            diag = np.array([v.diagonal for v in self.vehicles])
            speed = np.array([v.speed for v in self.vehicles])
            dist = np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=-1)
            # Same bound as RoadObject._is_colliding, with the first vehicle's speed.
            near = dist <= (diag[:, None] + diag[None, :]) / 2 + speed[:, None] * dt
            for i, j in zip(*np.nonzero(np.triu(near, 1)), strict=True):
                self.vehicles[i].handle_collisions(self.vehicles[j], dt)
        for vehicle in self.vehicles:
            for other in self.objects:
                vehicle.handle_collisions(other, dt)

    def _lane_members(self) -> dict:
        """lane index -> list of (s on that lane, entity), refreshed once per frame."""
        if self._cache_frame != self._frame:
            members: dict = {}
            for v in self.vehicles + self.objects:
                if isinstance(v, Landmark) or v.lane_index is None:
                    continue
                # A list, not a set: set order of str tuples changes with the hash seed.
                lanes = [v.lane_index]
                target = getattr(v, "target_lane_index", None)
                if target is not None and target != v.lane_index:
                    lanes.append(target)
                for ix in lanes:
                    s = self.network.get_lane(ix).local_coordinates(v.position)[0]
                    members.setdefault(ix, []).append((s, v))
            self._members = members
            self._cache_frame = self._frame
        return self._members

    def neighbour_vehicles(self, vehicle, lane_index=None):
        if not self.fast_neighbours:
            return super().neighbour_vehicles(vehicle, lane_index)
        lane_index = lane_index or vehicle.lane_index
        if not lane_index:
            return None, None
        lane = self.network.get_lane(lane_index)
        s = lane.local_coordinates(vehicle.position)[0]
        searched = [(lane_index, 0.0)]
        if self.neighbour_vehicles_connected_lanes:
            _from, _to, _id = lane_index
            for next_lanes in self.network.graph.get(_to, {}).values():
                if next_lanes:
                    nxt = next_lanes[_id] if _id < len(next_lanes) else next_lanes[0]
                    searched.append((self._lane_index_of[id(nxt)], lane.length))
            for to_dict in self.network.graph.values():
                prev_lanes = to_dict.get(_from)
                if prev_lanes:
                    prev = prev_lanes[_id] if _id < len(prev_lanes) else prev_lanes[0]
                    searched.append((self._lane_index_of[id(prev)], -prev.length))
        members = self._lane_members()
        s_front = s_rear = None
        v_front = v_rear = None
        seen = {id(vehicle)}
        for ix, offset in searched:
            for s_v, v in members.get(ix, ()):
                if id(v) in seen:
                    continue
                seen.add(id(v))
                s_v += offset
                if s <= s_v and (s_front is None or s_v <= s_front):
                    s_front, v_front = s_v, v
                if s_v < s and (s_rear is None or s_v > s_rear):
                    s_rear, v_rear = s_v, v
        return v_front, v_rear
