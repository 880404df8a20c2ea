"""Crafter in worlds far larger than stock (coi's explore task: 2000+ tiles a side), played
exactly as stock Crafter plays them, at a cost that does not grow with the world's area.

Stock Crafter is written for 64x64: world generation runs Python per tile (a minute at 2048x2048)
and every step visits every object and, each tenth step, every chunk (0.13 s a step there).
Here each of those does the same work on what can matter:

* generation: the same noise and the same random draws in the same order, compiled (numba);
* objects: only those near the player are visited (Crafter updates no other and draws none);
* balancing: every chunk in stock order, but a chunk's material count is remembered and
  re-counted only where the player can have changed a tile since;
* the fork (oracle): objects are shared with the origin until the fork touches them, then
  cloned attribute by attribute instead of by deepcopy.

Embedded into env-bridge next to coi_crafter.py, which uses it for worlds of LARGE_AREA tiles
or more; tests check it tile for tile and step for step against the stock code.
"""

import copy

import numba
import numpy as np
import opensimplex

from crafter import constants, engine, objects
from opensimplex.internals import _noise3

LARGE_AREA = 256 * 256
# Columns generated at a time: bounds the temporary arrays (a few MB) at any world height.
STRIP = 128
# Objects within this many tiles (each axis) of the player are the ones Crafter can touch in a
# step: it updates those within 2 * max(view) = 18 (L1) of the player, after the player moved
# one tile, and they reach one tile further; its view shows 4.
NEAR = 22
# Chunks whose material counts are re-counted before a balancing step: everything the player
# and the objects near it can have changed in the 10 steps since the last one.
RECOUNT = NEAR + 10 + 2

_MATERIALS = ('grass', 'path', 'coal', 'iron', 'diamond', 'lava', 'stone', 'sand', 'water',
              'tree')
_COW, _ZOMBIE, _SKELETON = 1, 2, 3


@numba.njit
def _field(x0, x1, height, size, z, perm, grad):
    """simplex.noise3(x / size, y / size, z) for the columns x0..x1, as stock computes it."""
    out = np.empty((x1 - x0, height))
    for x in range(x0, x1):
        for y in range(height):
            out[x - x0, y] = _noise3(x / size, y / size, z, perm, grad)
    return out


@numba.njit
def _materials(x0, start, water, mountain, perm, grad, u, ids, mat, tunnels):
    """Stock `worldgen._set_material` for one strip of columns, drawing from `u` in stock
    order; returns how many draws it took. The noise it only sometimes needs is computed
    only then, as stock does."""
    k = 0
    for i in range(start.shape[0]):
        x = x0 + i
        for y in range(start.shape[1]):
            s, w, m = start[i, y], water[i, y], mountain[i, y]
            if s > 0.5:
                mat[x, y] = ids[0]
            elif m > 0.15:
                if _noise3(x / 7, y / 7, 6, perm, grad) > 0.15 and m > 0.3:
                    mat[x, y] = ids[1]
                elif _noise3((2 * x) / 3, (y / 5) / 3, 7, perm, grad) > 0.4:
                    mat[x, y] = ids[1]
                    tunnels[x, y] = True
                elif _noise3((x / 5) / 3, (2 * y) / 3, 7, perm, grad) > 0.4:
                    mat[x, y] = ids[1]
                    tunnels[x, y] = True
                else:
                    placed = False
                    if _noise3(x / 8, y / 8, 1, perm, grad) > 0:
                        k += 1
                        if u[k - 1] > 0.85:
                            mat[x, y] = ids[2]
                            placed = True
                    if not placed and _noise3(x / 6, y / 6, 2, perm, grad) > 0.4:
                        k += 1
                        if u[k - 1] > 0.75:
                            mat[x, y] = ids[3]
                            placed = True
                    if not placed and m > 0.18:
                        k += 1
                        if u[k - 1] > 0.994:
                            mat[x, y] = ids[4]
                            placed = True
                    if not placed:
                        if m > 0.3 and _noise3(x / 5, y / 5, 6, perm, grad) > 0.35:
                            mat[x, y] = ids[5]
                        else:
                            mat[x, y] = ids[6]
            elif 0.25 < w <= 0.35 and _noise3(x / 9, y / 9, 4, perm, grad) > -0.2:
                mat[x, y] = ids[7]
            elif 0.3 < w:
                mat[x, y] = ids[8]
            elif _noise3(x / 7, y / 7, 5, perm, grad) > 0:
                k += 1
                mat[x, y] = ids[9] if u[k - 1] > 0.8 else ids[0]
            else:
                mat[x, y] = ids[0]
    return k


@numba.njit
def _objects(x0, x1, px, py, mat, tunnels, walkable, grass, path, u, kinds):
    """Stock `worldgen._set_object` for the columns x0..x1: writes each tile's creature kind
    (0: none) and returns the draws taken."""
    k = 0
    for x in range(x0, x1):
        for y in range(mat.shape[1]):
            m = mat[x, y]
            if not walkable[m]:
                continue
            d2 = (x - px) ** 2 + (y - py) ** 2
            if d2 > 9 and m == grass:
                k += 1
                if u[k - 1] > 0.985:
                    kinds[x - x0, y] = _COW
                    continue
            if d2 > 100:
                k += 1
                if u[k - 1] > 0.993:
                    kinds[x - x0, y] = _ZOMBIE
                    continue
            if m == path and tunnels[x, y]:
                k += 1
                if u[k - 1] > 0.95:
                    kinds[x - x0, y] = _SKELETON
    return k


def _draws(random, bound, kernel):
    """Runs `kernel(u)` on the next `bound` uniforms of `random`, then leaves `random` as if
    exactly the ones it used had been drawn one by one (RandomState.uniform() is
    random_sample())."""
    state = random.get_state()
    used = kernel(random.random_sample(bound))
    random.set_state(state)
    random.random_sample(used)


def generate_world(world, player):
    """`crafter.worldgen.generate_world`, the same world for the same random state."""
    random = world.random
    simplex = opensimplex.OpenSimplex(seed=random.randint(0, 2 ** 31 - 1))
    perm, grad = simplex._perm, simplex._perm_grad_index3
    width, height = world.area
    px, py = int(player.pos[0]), int(player.pos[1])
    ids = np.array([world._mat_ids[name] for name in _MATERIALS], np.uint8)
    mat = world._mat_map
    tunnels = np.zeros(world.area, bool)
    ys = np.arange(height)[None, :]
    for x0 in range(0, width, STRIP):
        x1 = min(x0 + STRIP, width)
        xs = np.arange(x0, x1)[:, None]
        start = 4 - np.sqrt((xs - px) ** 2 + (ys - py) ** 2)
        start = start + 2 * _field(x0, x1, height, 3, 8, perm, grad)
        with np.errstate(over='ignore'):
            start = 1 / (1 + np.exp(-start))
        water = _field(x0, x1, height, 15, 3, perm, grad)
        water = water + 0.15 * _field(x0, x1, height, 5, 3, perm, grad)
        water = water + 0.1
        water = water - 2 * start
        mountain = _field(x0, x1, height, 15, 0, perm, grad)
        mountain = mountain + 0.3 * _field(x0, x1, height, 5, 0, perm, grad)
        mountain = mountain / (1 + 0.3)
        mountain = mountain - (4 * start + 0.3 * water)
        _draws(random, 3 * start.size, lambda u: _materials(
            x0, start, water, mountain, perm, grad, u, ids, mat, tunnels))
    walkable = np.zeros(256, bool)
    walkable[[world._mat_ids[name] for name in constants.walkable]] = True
    grass, path = world._mat_ids['grass'], world._mat_ids['path']
    for x0 in range(0, width, STRIP):
        x1 = min(x0 + STRIP, width)
        kinds = np.zeros((x1 - x0, height), np.uint8)
        _draws(random, 3 * kinds.size, lambda u: _objects(
            x0, x1, px, py, mat, tunnels, walkable, grass, path, u, kinds))
        for i, y in zip(*np.nonzero(kinds)):
            pos, kind = (x0 + int(i), int(y)), kinds[i, y]
            if kind == _COW:
                world.add(objects.Cow(world, pos))
            elif kind == _ZOMBIE:
                world.add(objects.Zombie(world, pos, player))
            else:
                world.add(objects.Skeleton(world, pos, player))


class LocalWorld(engine.World):
    """A World whose `objects` are those near the player, in the world's order: Crafter's step
    and view look at no other (see NEAR). Everything else is stock."""

    @property
    def objects(self):
        player = self._objects[1] if len(self._objects) > 1 else None
        if not isinstance(player, objects.Player):
            return [obj for obj in self._objects if obj]
        x, y = int(player.pos[0]), int(player.pos[1])
        window = self._obj_map[max(x - NEAR, 0):x + NEAR + 1, max(y - NEAR, 0):y + NEAR + 1]
        # Object indices only grow, so ascending indices are the world's list order.
        return [self._objects[i] for i in np.unique(window).tolist() if i]


class NoSemanticView(engine.SemanticView):
    """Crafter's step builds a semantic map of the whole world for its info dict, which the
    bridge drops: skip it."""

    def __call__(self):
        return None


def install(env):
    """Makes `env` (before its first reset) a large-world env."""
    env._world.__class__ = LocalWorld
    env._sem_view.__class__ = NoSemanticView


class Counts:
    """Tiles of a material per chunk, counted once and re-counted only near the player."""

    def __init__(self):
        self._counts = {}

    def copy(self):
        other = Counts()
        other._counts = dict(self._counts)
        return other

    def clear(self):
        self._counts.clear()

    def fill(self, world, materials):
        """Counts `materials` in every chunk of a freshly generated `world` at once (numpy over
        the whole map), so that the first balancing step does not count 20,000 chunks one by
        one in Python (0.7 s at 2048², longer than a heartbeat timeout allows)."""
        csx, csy = world._chunk_size
        width, height = world.area
        padded = (-(-width // csx) * csx, -(-height // csy) * csy)
        for material in materials:
            hits = np.zeros(padded, np.int32)
            hits[:width, :height] = world._mat_map == world._mat_ids[material]
            per_chunk = hits.reshape(padded[0] // csx, csx, padded[1] // csy, csy).sum(axis=(1, 3))
            for key in world._chunks:
                self._counts[(key, material)] = int(per_chunk[key[0] // csx, key[2] // csy])

    def forget_near(self, world, player):
        """Before a step that balances: the tiles the player can have changed since the last
        one are all within RECOUNT of it now."""
        x, y = int(player.pos[0]), int(player.pos[1])
        csx, csy = world._chunk_size
        width, height = world.area
        xs = range(max(x - RECOUNT, 0) // csx, min(x + RECOUNT, width - 1) // csx + 1)
        ys = range(max(y - RECOUNT, 0) // csy, min(y + RECOUNT, height - 1) // csy + 1)
        for cx in xs:
            for cy in ys:
                key = world.chunk_key((cx * csx, cy * csy))
                for material in ('grass', 'path'):
                    self._counts.pop((key, material), None)

    def get(self, world, chunk, material):
        key = (chunk, material)
        count = self._counts.get(key)
        if count is None:
            count = self._counts[key] = int(world.mask(*chunk, material).sum())
        return count


def balance_object(env, counts, sort_key, chunk, objs, cls, material, span_dist, despan_dist,
                   spawn_prob, despawn_prob, ctor, target_fn):
    """`crafter.Env._balance_object` on `sort_key`-ordered `objs`, with the material count
    from `counts` and the ordering done only when a creature is picked."""
    xmin, xmax, ymin, ymax = chunk
    world = env._world
    random = world.random
    present = 0
    for obj in objs:
        if isinstance(obj, cls):
            present += 1
    target_min, target_max = target_fn(present, counts.get(world, chunk, material))
    if present < int(target_min) and random.uniform() < spawn_prob:
        mask = world.mask(*chunk, material)
        xs = np.tile(np.arange(xmin, xmax)[:, None], [1, ymax - ymin])
        ys = np.tile(np.arange(ymin, ymax)[None, :], [xmax - xmin, 1])
        xs, ys = xs[mask], ys[mask]
        i = random.randint(0, len(xs))
        pos = np.array((xs[i], ys[i]))
        empty = world[pos][1] is None
        away = env._player.distance(pos) >= span_dist
        if empty and away:
            world.add(ctor(pos))
    elif present > int(target_max) and random.uniform() < despawn_prob:
        creatures = [obj for obj in sorted(objs, key=sort_key) if isinstance(obj, cls)]
        obj = creatures[random.randint(0, len(creatures))]
        away = env._player.distance(obj.pos) >= despan_dist
        if away:
            world.remove(obj)


# Crafter's creatures and what each holds: a position array, a dict of counts (health), the
# world, its random generator, maybe the player, and plain values.
_PLAIN_ATTRS = {'world', 'pos', 'random', 'inventory', 'removed'}
_KNOWN = {
    objects.Cow: _PLAIN_ATTRS,
    objects.Zombie: _PLAIN_ATTRS | {'player', 'cooldown'},
    objects.Skeleton: _PLAIN_ATTRS | {'player', 'reload'},
    objects.Arrow: _PLAIN_ATTRS | {'facing'},
    objects.Plant: _PLAIN_ATTRS | {'grown'},
    objects.Fence: _PLAIN_ATTRS,
}


def _clone(obj, world, player, memo):
    """A copy of `obj` living in `world` (its player: `player`)."""
    cls = type(obj)
    if _KNOWN.get(cls) != obj.__dict__.keys():
        # Not a creature as Crafter 1.8.3 makes them: copy it the general way.
        return copy.deepcopy(obj, memo)
    state = obj.__dict__.copy()
    state['world'] = world
    state['random'] = world.random
    state['pos'] = obj.pos.copy()
    state['inventory'] = obj.inventory.copy()
    if 'player' in state:
        state['player'] = player
    if isinstance(state.get('facing'), np.ndarray):
        state['facing'] = state['facing'].copy()
    other = object.__new__(cls)
    other.__dict__ = state
    return other


class ForkWorld(LocalWorld):
    """A fork's world. It shares its objects and chunk sets with the world it was forked from
    until it touches them: every way Crafter reaches an object (`objects`, `world[pos]`,
    `nearby`, `remove`, `move`) hands out the fork's own clone, made on first touch, and a
    chunk's set is copied before it changes. A short rollout touches a few dozen of the world's
    objects, so a fork costs the arrays, not the 25,000 objects of a large world.

    Clones are made from the origin's objects as they are now, so the origin must not step
    while the fork lives (the oracle rolls a fork out and drops it before the next real step);
    a fork that finds its origin stepped refuses to go on."""

    def _fork_from(self, origin_env, player, memo):
        self._origin = origin_env, origin_env._step
        self._player, self._memo = player, memo
        self._owned_chunks = set()

    def _check_origin(self):
        env, step = self._origin
        if env._step != step:
            raise RuntimeError('the world this fork was made from has stepped since')

    def _own(self, obj):
        if obj is None or obj.world is self:
            return obj
        self._check_origin()
        clone = _clone(obj, self, self._player, self._memo)
        self._objects[self._obj_map[tuple(obj.pos)]] = clone
        objs = self._own_chunk(self.chunk_key(obj.pos))
        objs.discard(obj)
        objs.add(clone)
        return clone

    def _own_chunk(self, key):
        if key not in self._owned_chunks:
            self._owned_chunks.add(key)
            self._chunks[key] = set(self._chunks[key])
        return self._chunks[key]

    @property
    def objects(self):
        # Crafter's step starts here: a fork of an origin that stepped since stops at once.
        self._check_origin()
        return [self._own(obj) for obj in super().objects]

    def __getitem__(self, pos):
        material, obj = super().__getitem__(pos)
        return material, self._own(obj)

    def nearby(self, pos, distance):
        materials, objs = super().nearby(pos, distance)
        return materials, {self._own(obj) for obj in objs}

    def add(self, obj):
        self._own_chunk(self.chunk_key(obj.pos))
        super().add(obj)

    def remove(self, obj):
        obj = self._own(obj)
        self._own_chunk(self.chunk_key(obj.pos))
        super().remove(obj)

    def move(self, obj, pos):
        obj = self._own(obj)
        self._own_chunk(self.chunk_key(obj.pos))
        self._own_chunk(self.chunk_key(pos))
        super().move(obj, pos)


def fork_env(env, shared):
    """A copy of `env` (its rule hooks removed by the caller) whose world is a ForkWorld: the
    object list and the chunk map are copied shallowly, the rest deep-copied; `shared` objects
    are not copied."""
    world = env._world
    memo = {id(v): v for v in shared}
    memo[id(world._objects)] = list(world._objects)
    memo[id(world._chunks)] = world._chunks.copy()
    # The world, its generator and the player map to their copies in memo after this, as
    # _clone's general way needs.
    copied = copy.deepcopy(env, memo)
    new_world, new_player = copied._world, copied._player
    new_world.__class__ = ForkWorld
    new_world._fork_from(env, new_player, memo)
    # The player is the one object deep-copied with the env: put it in the fork's list and set.
    index = new_world._obj_map[tuple(new_player.pos)]
    new_world._objects[index] = new_player
    objs = new_world._own_chunk(new_world.chunk_key(new_player.pos))
    objs.discard(env._player)
    objs.add(new_player)
    return copied
