"""One ViZDoom game, driven by an actor over this process's stdin and stdout.

Started as `python lsa_env.py CFG` by the actor (the `vizdoom` crate's `process` module holds
the other side and the protocol's description). All numbers are little-endian.

  hello, once:  b"LSAV", u16 version, u16 width, u16 height
  request:      u8 op, then for op 1 (reset) u32 length and that many bytes of console
                commands, one per line; for ops 2 and 3 (tic) u8 button (0 turn left, 1 turn
                right, 2 forward); op 0 ends the process
  reply:        u8 status (0: the episode goes on; 1: the engine ended it), f64 x, f64 y,
                f64 angle (degrees), u32 episode tic, then, for ops 1 and 2, width*height*3
                bytes of RGB and width*height bytes of depth

A reset starts a new episode, sends the commands, and plays one tic with no button, in which
they run. A tic plays one tic holding the button; op 3's reply leaves the frame out, for a
player that does not look (the engine renders the tic all the same: it updates the player's
position only with the picture). Anything wrong is one line on stderr and exit status 1.
"""
import os
import struct
import sys

VERSION = 2


def main():
    if len(sys.argv) != 2:
        sys.exit("usage: lsa_env.py CFG")
    try:
        import vizdoom as vzd
    except ImportError as e:
        sys.exit(f"the vizdoom package is missing from this Python ({sys.executable}): {e}")
    # The protocol runs on private copies of stdin and stdout, closed on exec (os.dup's), and
    # fds 0 and 1 become /dev/null and stderr: the engine that game.init() starts as a child
    # process inherits neither pipe, so if this process dies the actor reads the end of the
    # pipe instead of waiting on the engine's copy of it.
    inp, out = os.fdopen(os.dup(0), "rb"), os.fdopen(os.dup(1), "wb")
    os.dup2(os.open(os.devnull, os.O_RDONLY), 0)
    os.dup2(2, 1)
    game = vzd.DoomGame()
    game.load_config(sys.argv[1])
    game.set_window_visible(False)
    game.init()
    width, height = game.get_screen_width(), game.get_screen_height()
    if game.get_screen_format() != vzd.ScreenFormat.RGB24 or not game.is_depth_buffer_enabled():
        sys.exit(f"{sys.argv[1]}: the scenario must render RGB24 with a depth buffer")
    buttons = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
    idle = [0, 0, 0]
    out.write(b"LSAV" + struct.pack("<HHH", VERSION, width, height))
    out.flush()
    ended = struct.pack("<BdddI", 1, 0.0, 0.0, 0.0, 0)
    blank = bytes(width * height * 4)
    pose = [vzd.GameVariable.POSITION_X, vzd.GameVariable.POSITION_Y, vzd.GameVariable.ANGLE]

    def reply(with_frame):
        if game.is_episode_finished():
            out.write(ended + blank if with_frame else ended)
        elif with_frame:
            state = game.get_state()
            x, y, angle = state.game_variables[:3]
            out.write(struct.pack("<BdddI", 0, x, y, angle, game.get_episode_time()))
            out.write(state.screen_buffer.tobytes())
            out.write(state.depth_buffer.tobytes())
        else:
            x, y, angle = (game.get_game_variable(v) for v in pose)
            out.write(struct.pack("<BdddI", 0, x, y, angle, game.get_episode_time()))
        out.flush()

    while True:
        op = inp.read(1)
        if not op or op[0] == 0:
            break
        if op[0] == 1:
            (length,) = struct.unpack("<I", inp.read(4))
            commands = inp.read(length).decode()
            game.new_episode()
            for command in commands.splitlines():
                game.send_game_command(command)
            game.make_action(idle, 1)
        elif op[0] in (2, 3):
            button = inp.read(1)[0]
            if button > 2:
                sys.exit(f"button {button} is not 0, 1 or 2")
            game.make_action(buttons[button], 1)
        else:
            sys.exit(f"unknown request {op[0]}")
        reply(op[0] != 3)
    game.close()


if __name__ == "__main__":
    main()
