<?xml version="1.0" encoding="utf-8"?>
<!-- conductor_gold_directional.xml with fitted materials replaced by phongval_phong (classic): floor_white, gold -->
<scene version="3.0.0">
    <integrator type="direct" />
    <sensor type="perspective">
        <float name="fov" value="40" />
        <transform name="to_world">
            <lookat origin="0, 2.5, 6" target="0, 0.8, 0" up="0, 1, 0" />
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="64" />
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="160" />
            <integer name="height" value="120" />
            <rfilter type="box" />
        </film>
    </sensor>
    <bsdf type="phongval_phong" id="floor_white">
        <rgb name="k_d" value="0.15915601772462515, 0.1591560176973125, 0.15915601777453683" />
        <rgb name="k_s" value="0.0, 0.0, 0.0" />
        <float name="n" value="1.0" />
        <string name="variant" value="classic" />
    </bsdf>
    <shape type="rectangle" id="floor">
        <transform name="to_world">
            <rotate x="1" angle="-90" />
            <scale value="6" />
        </transform>
        <ref id="floor_white" />
    </shape>
    <bsdf type="phongval_phong" id="gold">
        <rgb name="k_d" value="0.05345965004861904, 0.04435513105671572, 0.017840555066908504" />
        <rgb name="k_s" value="7.227625842354802, 5.9851106241675645, 2.4271587574767453" />
        <float name="n" value="59.848208728900644" />
        <string name="variant" value="classic" />
    </bsdf>
    <shape type="sphere" id="ball">
        <point name="center" value="0, 1, 0" />
        <float name="radius" value="1" />
        <ref id="gold" />
    </shape>
    <emitter type="directional" id="sun">
        <vector name="direction" value="-0.4, -1, -0.5" />
        <rgb name="irradiance" value="3, 3, 3" />
    </emitter>
</scene>
