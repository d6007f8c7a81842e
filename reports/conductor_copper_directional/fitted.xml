<?xml version="1.0" encoding="utf-8"?>
<!-- conductor_copper_directional.xml with fitted materials replaced by phongval_phong (classic): copper, floor_white -->
<scene version="3.0.0">
    <path value="../../reference_scenes" />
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
        <rgb name="k_d" value="0.15915493811507025, 0.15915493811507023, 0.15915493811507017" />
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
    <bsdf type="phongval_phong" id="copper">
        <rgb name="k_d" value="0.05334023175661936, 0.034523853483792465, 0.028363702705995093" />
        <rgb name="k_s" value="7.058306876707068, 4.5963387683677945, 3.7945386036378137" />
        <float name="n" value="60.05601680470518" />
        <string name="variant" value="classic" />
    </bsdf>
    <shape type="sphere" id="ball">
        <point name="center" value="0, 1, 0" />
        <float name="radius" value="1" />
        <ref id="copper" />
    </shape>
    <emitter type="directional" id="sun">
        <vector name="direction" value="-0.4, -1, -0.5" />
        <rgb name="irradiance" value="3, 3, 3" />
    </emitter>
</scene>
