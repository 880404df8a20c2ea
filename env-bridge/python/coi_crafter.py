"""Crafter behind coi's env-bridge: determinism fix, evaluation rules, compact state.

Embedded into the env-bridge binary and run by its Python interpreter. It only imports
`crafter` and `numpy`; everything it returns is a numpy array or a plain number so that the
Rust side can copy it straight into shared memory.
"""

import copy

import numpy as np

import crafter
import coi_large_world as large
from crafter import constants, objects, worldgen

ITEMS = list(constants.items.keys())
ACHIEVEMENTS = list(constants.achievements)
WINDOW = 64
UNIT, ICON, DIGIT = 7, 5, 4  # a tile's, an inventory icon's and a digit's side (env.render)
HOSTILE = (objects.Zombie, objects.Skeleton, objects.Arrow)


def _object_key(obj):
    return (int(obj.pos[0]), int(obj.pos[1]), type(obj).__name__)


class Bridge:
    """One Crafter world with coi's rules. `reset(seed)` makes the same world as a fresh
    `crafter.Env(seed=seed)` would; seed + actions reproduce identical frames."""

    def __init__(self, area, length, peaceful, survival_loss, constant_daylight,
                 start_inventory, rust_render=False, large_world=None):
        self.env = crafter.Env(area=tuple(area), length=length or None, seed=0)
        # Rust draws the frame from `view()`; Crafter's render only draws the night noise.
        self.rust_render = bool(rust_render)
        self._noise = None
        self._mat_textures = None
        self._texture_index = {n: i for i, n in enumerate(sorted(self.env._textures._originals))}
        # Large worlds take coi_large_world's equivalent paths (None: by area; tests force it).
        if large_world is None:
            large_world = area[0] * area[1] >= large.LARGE_AREA
        self.large = bool(large_world)
        self._counts = large.Counts()
        if self.large:
            large.install(self.env)
        self.peaceful = bool(peaceful)
        self.survival_loss = bool(survival_loss)
        self.constant_daylight = bool(constant_daylight)
        unknown = [k for k in start_inventory if k not in ITEMS]
        if unknown:
            raise ValueError(f"unknown start inventory items {unknown}; known: {ITEMS}")
        self.start_inventory = dict(start_inventory)
        self._install_rules()

    def _install_rules(self):
        env = self.env
        stock_balance = env._balance_chunk
        stock_update_time = env._update_time

        large_balancing = self._large_balancing()

        def balance_chunk(chunk, objs):
            if self.large:
                for creature in large_balancing:
                    large.balance_object(env, self._counts, _object_key, chunk, objs, *creature)
                return
            # Crafter keeps a chunk's objects in a set whose order depends on memory addresses;
            # the despawn choice indexes into it. Sorting by position makes it reproducible.
            ordered = sorted(objs, key=_object_key)
            if self.peaceful:
                env._balance_object(
                    chunk, ordered, objects.Cow, 'grass', 5, 5, 0.01, 0.1,
                    lambda pos: objects.Cow(env._world, pos),
                    lambda num, space: (0 if space < 30 else 1,
                                        1.5 + env._world.daylight))
            else:
                stock_balance(chunk, ordered)

        def update_time():
            if self.constant_daylight:
                env._world.daylight = 1.0
            else:
                stock_update_time()

        env._balance_chunk = balance_chunk
        env._update_time = update_time
        if self.rust_render:
            local = env._local_view

            def render(size=None):
                # Crafter's LocalView._noise draws this, and only this, from the world's stream
                # (at night): drawing it here keeps every world and episode as Crafter's own.
                world = env._world
                self._noise = (world.random.uniform(32, 127, tuple(local._grid * UNIT))
                               if world.daylight < 0.5 else None)
                return None

            env.render = render

    def _large_balancing(self):
        """balance_chunk's creatures (stock, or peaceful: cows only) as arguments of
        coi_large_world.balance_object."""
        env = self.env

        def light():
            return env._world.daylight

        cows = (objects.Cow, 'grass', 5, 5, 0.01, 0.1,
                lambda pos: objects.Cow(env._world, pos),
                lambda num, space: (0 if space < 30 else 1, 1.5 + light()))
        if self.peaceful:
            return [cows]
        return [
            (objects.Zombie, 'grass', 6, 0, 0.3, 0.4,
             lambda pos: objects.Zombie(env._world, pos, env._player),
             lambda num, space: (0 if space < 50 else 3.5 - 3 * light(), 3.5 - 3 * light())),
            (objects.Skeleton, 'path', 7, 7, 0.1, 0.1,
             lambda pos: objects.Skeleton(env._world, pos, env._player),
             lambda num, space: (0 if space < 6 else 1, 2)),
            cows,
        ]

    def _apply_player_rules(self):
        player = self.env._player
        if not self.survival_loss:
            # Hunger, thirst and fatigue never accumulate, so food, drink and energy stay full.
            player._update_life_stats = lambda: None
        for name, count in self.start_inventory.items():
            player.inventory[name] = int(count)

    def _remove_hostiles(self, everywhere=False):
        world = self.env._world
        # A large world's `objects` are those near the player; after the reset has removed
        # every hostile, none can appear anywhere else (balancing only makes cows).
        found = [o for o in world._objects if o] if everywhere else world.objects
        for obj in found:
            if isinstance(obj, HOSTILE):
                world.remove(obj)

    def reset(self, seed):
        env = self.env
        env._seed = int(seed)
        env._episode = 0
        self._counts.clear()
        if self.large:
            stock, worldgen.generate_world = worldgen.generate_world, large.generate_world
            try:
                env.reset()
            finally:
                worldgen.generate_world = stock
        else:
            env.reset()
        self._apply_player_rules()
        if self.peaceful:
            self._remove_hostiles(everywhere=True)
        if self.large:
            # Within the heartbeated world generation, not on the first balancing step.
            self._counts.fill(env._world, {creature[1] for creature in self._large_balancing()})
        # Re-render: the rules may have changed the inventory or removed creatures in view.
        obs = env.render()
        return self.view() if self.rust_render else obs

    def step(self, action):
        if self.large and (self.env._step + 1) % 10 == 0:
            # Crafter balances chunks on this step.
            self._counts.forget_near(self.env._world, self.env._player)
        if self.peaceful:
            self._remove_hostiles()
        obs, _reward, done, _info = self.env.step(int(action))
        if self.peaceful:
            # Arrows or zombies can only appear through chunk balancing, which is patched;
            # this is a second guard for worldgen tunnels reached later.
            self._remove_hostiles()
        dead = self.env._player.health <= 0
        return (self.view() if self.rust_render else obs), bool(done), bool(dead)

    def textures(self):
        """What Rust's renderer needs once: (tile names and 7-px textures, the 16 items'
        5-px icons, the 4-px digits 1..9 and 'unknown' (a zero count is not drawn), the local view's night vignette),
        every texture `[x][y][rgb(a)]` as Crafter's own `Textures` holds it."""
        env = self.env
        if tuple(env._view) != (9, 9) or tuple(env._size) != (64, 64):
            raise ValueError(f"Rust renders 64x64 frames of a 9x9 view, not {env._size} of {env._view}")
        textures = env._textures
        names = sorted(self._texture_index, key=self._texture_index.get)
        tiles = [(n, textures.get(n, (UNIT, UNIT))) for n in names]
        icons = [(n, textures.get(n, (ICON, ICON))) for n in ITEMS]
        digits = [(n, textures.get(n, (DIGIT, DIGIT))) for n in [str(i) for i in range(1, 10)] + ['unknown']]
        local = env._local_view
        shape = tuple(local._grid * UNIT) + (3,)
        vignette = np.ascontiguousarray(local._vignette(shape, 0.5), dtype=np.float64)
        return tiles, icons, digits, vignette

    def view(self):
        """This frame for Rust's renderer: (tile texture index per grid cell [x][y], -1 outside
        the world; creatures in view as (grid x, grid y, texture index); daylight; sleeping;
        the night noise Crafter's render drew, or None)."""
        env = self.env
        world = env._world
        names = world._mat_names
        if self._mat_textures is None or len(self._mat_textures) != len(names):
            index = self._texture_index
            self._mat_textures = np.array([index['unknown' if names[i] is None else names[i]]
                                           for i in range(len(names))], np.int16)
        grid = env._local_view._grid
        px, py = int(env._player.pos[0]), int(env._player.pos[1])
        x0, y0 = px - int(grid[0]) // 2, py - int(grid[1]) // 2
        wx0, wy0 = max(x0, 0), max(y0, 0)
        wx1 = min(x0 + int(grid[0]), world.area[0])
        wy1 = min(y0 + int(grid[1]), world.area[1])
        tiles = np.full((int(grid[0]), int(grid[1])), -1, np.int16)
        tiles[wx0 - x0:wx1 - x0, wy0 - y0:wy1 - y0] = self._mat_textures[world._mat_map[wx0:wx1, wy0:wy1]]
        found = world._obj_map[wx0:wx1, wy0:wy1]
        index = self._texture_index
        creatures = [(int(o.pos[0]) - x0, int(o.pos[1]) - y0, index[o.texture])
                     for o in (world._objects[i] for i in found[found > 0].tolist())]
        creatures = np.array(creatures, np.int16).reshape(-1, 3)
        return tiles, creatures, float(world.daylight), int(bool(env._player.sleeping)), self._noise

    def state(self):
        """(pos_x, pos_y, facing_x, facing_y, sleeping, daylight, inventory u8[16],
        achievements u32[22], semantic u8[64, 64] indexed [x, y] around the player)."""
        env = self.env
        world = env._world
        player = env._player
        px, py = int(player.pos[0]), int(player.pos[1])
        half = WINDOW // 2
        window = np.zeros((WINDOW, WINDOW), np.uint8)
        x0, y0 = px - half, py - half
        wx0, wy0 = max(x0, 0), max(y0, 0)
        wx1 = min(x0 + WINDOW, world.area[0])
        wy1 = min(y0 + WINDOW, world.area[1])
        window[wx0 - x0:wx1 - x0, wy0 - y0:wy1 - y0] = world._mat_map[wx0:wx1, wy0:wy1]
        obj_ids = env._sem_view._obj_ids
        if self.large:
            # The window's objects straight from the object map (one object a tile at most).
            found = world._obj_map[wx0:wx1, wy0:wy1]
            for i in np.unique(found).tolist():
                if i:
                    obj = world._objects[i]
                    window[int(obj.pos[0]) - x0, int(obj.pos[1]) - y0] = obj_ids[type(obj)]
        else:
            for obj in world.objects:
                ox, oy = int(obj.pos[0]) - x0, int(obj.pos[1]) - y0
                if 0 <= ox < WINDOW and 0 <= oy < WINDOW:
                    window[ox, oy] = obj_ids[type(obj)]
        inventory = np.array([player.inventory[k] for k in ITEMS], np.uint8)
        achievements = np.array([player.achievements[k] for k in ACHIEVEMENTS], np.uint32)
        return (px, py, int(player.facing[0]), int(player.facing[1]),
                int(bool(player.sleeping)), float(world.daylight), inventory, achievements,
                window)

    def fork(self):
        """An independent copy of this world, to step without touching it (the oracle).
        The rule hooks are closures over their env, so the copy gets its own."""
        env = self.env
        hooks = env._balance_chunk, env._update_time
        del env._balance_chunk, env._update_time
        if self.rust_render:
            render = env.render
            del env.render
        try:
            # Textures are read-only and large: share them.
            if self.large:
                copied = large.fork_env(env, [env._textures])
            else:
                copied = copy.deepcopy(env, {id(env._textures): env._textures})
        finally:
            env._balance_chunk, env._update_time = hooks
            if self.rust_render:
                env.render = render
        other = copy.copy(self)
        other.env = copied
        other._counts = self._counts.copy()
        other._install_rules()
        return other

    def world_size(self):
        return tuple(int(v) for v in self.env._world.area)
