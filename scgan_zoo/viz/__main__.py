"""``python -m scgan_zoo.viz``: predictions over the map, one PNG per scenario (`scgan_zoo.viz.forecasts`)."""

from scgan_zoo.viz.forecasts import main

if __name__ == "__main__":
    main()
